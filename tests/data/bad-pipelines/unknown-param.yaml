# expect: 6:24 stage synth has no param 'cuont'
pipeline: t
steps:
  a:
    stage: synth
    params: {count: 3, cuont: 4}
