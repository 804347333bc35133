# expect: 2:1 the pipeline must be a mapping, not a list
- pipeline: t
- steps: {}
