# expect: 4:37 matrix count must be a non-empty list
pipeline: t
steps:
  a: {stage: synth, matrix: {count: []}, params: {kind: armchair, count: 2}}
