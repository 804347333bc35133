# expect: 6:21 param count is a int, not a list
pipeline: t
steps:
  a:
    stage: synth
    params: {count: [1, 2]}
