# expect: 7:18 step armchairs (synth) has no output 'mesh' (outputs: meshes, counterparts)
pipeline: t
steps:
  armchairs: {stage: synth}
  count:
    stage: tcount
    in: {meshes: armchairs.mesh}
