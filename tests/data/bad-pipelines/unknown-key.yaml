# expect: 5:5 unknown key 'parms' in steps.a (expected: stage, in, params, resources, shards, matrix, doc)
pipeline: t
steps:
  a:
    parms: {count: 3}
    stage: synth
