# expect: - invalid YAML
pipeline: t
steps:
  a:
    stage: synth
   params: {}
