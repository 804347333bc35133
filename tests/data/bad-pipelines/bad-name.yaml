# expect: 4:3 '9lives' is not a valid name
pipeline: t
steps:
  9lives: {stage: synth}
