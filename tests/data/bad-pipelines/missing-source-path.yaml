# expect: 4:16 source data: path '/nonexistent/trishift/shapes' does not exist
pipeline: t
sources:
  data: {path: /nonexistent/trishift/shapes}
steps:
  a: {stage: synth}
