# expect: 4:78 undefined variable ${matrix.cnt} (the step's matrix keys: count)
pipeline: t
steps:
  a: {stage: synth, matrix: {count: [2, 3]}, params: {kind: armchair, count: "${matrix.cnt}"}}
