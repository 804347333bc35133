# expect: 9:28 param channel_mult: expected an integer
pipeline: t
steps:
  a:
    stage: synth
  m:
    stage: train
    in: {planes: a.meshes}
    params: {channel_mult: "1,x"}
