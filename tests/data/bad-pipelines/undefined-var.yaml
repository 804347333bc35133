# expect: 7:21 undefined variable ${cnt} (vars: count)
pipeline: t
vars: {count: 3}
steps:
  a:
    stage: synth
    params: {count: "${cnt}"}
