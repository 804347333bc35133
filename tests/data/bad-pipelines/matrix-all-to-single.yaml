# expect: 5:39 names every instance of a matrix (use a list input)
pipeline: t
steps:
  a: {stage: synth, matrix: {count: [2, 3]}, params: {kind: armchair, count: "${matrix.count}"}}
  c: {stage: watertight, in: {meshes: a@*.meshes}}
