# expect: 7:18 input meshes: no step named 'armchair' (steps: armchairs, count)
pipeline: t
steps:
  armchairs: {stage: synth}
  count:
    stage: tcount
    in: {meshes: armchair.meshes}
