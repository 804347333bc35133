# expect: 4:14 unknown stage 'synthh' (known:
pipeline: t
steps:
  a: {stage: synthh}
