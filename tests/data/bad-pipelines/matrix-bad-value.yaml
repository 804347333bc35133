# expect: 4:37 'two words' cannot be part of a step name
pipeline: t
steps:
  a: {stage: synth, matrix: {k: [2, "two words"]}, params: {kind: armchair, count: 2}}
