# expect: 6:21 param count: expected an integer, got 'many'
pipeline: t
steps:
  a:
    stage: synth
    params: {count: many}
