# expect: 2:1  must be a mapping, not a list
- pipeline: t
- steps: {}
