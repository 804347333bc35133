# expect: 6:29 param test_fraction: 1e400 is not a finite number
pipeline: t
steps:
  a:
    stage: synth
    params: {test_fraction: 1e400}
