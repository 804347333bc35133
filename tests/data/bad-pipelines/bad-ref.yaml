# expect: 5:39 input meshes: 'armchairs' is not STEP.OUTPUT or sources.NAME
pipeline: t
steps:
  armchairs: {stage: synth}
  count: {stage: tcount, in: {meshes: armchairs}}
