# expect: 6:20 param kind: 'sofa' is not one of: armchair
pipeline: t
steps:
  a:
    stage: synth
    params: {kind: sofa}
