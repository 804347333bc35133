# expect: 4:29 matrix gives the step name a@2 twice
pipeline: t
steps:
  a: {stage: synth, matrix: {count: [2, 3, 2]}, params: {kind: armchair, count: "${matrix.count}"}}
