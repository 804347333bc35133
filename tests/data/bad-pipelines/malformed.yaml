# expect: - invalid YAML
pipeline: t
steps:
  a: {stage: synth, params: {count: 3}
  b: {stage: synth}
