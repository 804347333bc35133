# expect: 5:29 YAML aliases (*p) are not supported
pipeline: t
steps:
  a: {stage: synth, params: &p {count: 3}}
  b: {stage: synth, params: *p}
