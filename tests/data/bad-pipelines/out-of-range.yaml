# expect: 6:21 param count: 0 is below the minimum 1
pipeline: t
steps:
  a:
    stage: synth
    params: {count: 0}
