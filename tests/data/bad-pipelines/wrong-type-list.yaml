# expect: 6:21 param count takes one int value, not a list
pipeline: t
steps:
  a:
    stage: synth
    params: {count: [1, 2]}
