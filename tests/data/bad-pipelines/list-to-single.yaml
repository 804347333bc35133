# expect: 6:39 input meshes takes one meshset, not a list
pipeline: t
steps:
  a: {stage: synth, params: {kind: armchair, count: 2}}
  b: {stage: synth, params: {kind: armchair, count: 3}}
  c: {stage: watertight, in: {meshes: [a.meshes, b.meshes]}}
