# expect: 2:1 is missing the required key 'steps'
pipeline: t
