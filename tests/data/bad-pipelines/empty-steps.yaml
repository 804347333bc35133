# expect: 3:8 steps needs at least 1 entry
pipeline: t
steps: {}
