# expect: 4:3 'sources' is reserved
pipeline: t
steps:
  sources: {stage: synth}
