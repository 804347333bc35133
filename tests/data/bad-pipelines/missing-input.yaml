# expect: 5:3 step count: stage tcount needs input 'meshes' (a meshset)
pipeline: t
steps:
  a: {stage: synth}
  count: {stage: tcount}
