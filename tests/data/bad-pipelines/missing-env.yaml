# expect: 4:16 environment variable TRISHIFT_SURELY_UNSET_VAR is not set
pipeline: t
sources:
  data: {path: "${env.TRISHIFT_SURELY_UNSET_VAR}/shapes"}
steps:
  a: {stage: synth}
