# expect: 3:8 steps must be a mapping, not a list
pipeline: t
steps: [a, b]
