# expect: 5:39 no step named 'a@4'
pipeline: t
steps:
  a: {stage: synth, matrix: {count: [2, 3]}, params: {kind: armchair, count: "${matrix.count}"}}
  c: {stage: watertight, in: {meshes: a@4.meshes}}
