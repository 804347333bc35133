# expect: 9:20 param seed: expected an integer
pipeline: t
steps:
  a:
    stage: synth
  f:
    stage: fit
    in: {samples: a.meshes}
    params: {seed: x}
