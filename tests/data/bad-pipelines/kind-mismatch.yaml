# expect: 8:18 input meshes expects a meshset, but counted.summary is a text
pipeline: t
steps:
  armchairs: {stage: synth}
  counted: {stage: tcount, in: {meshes: armchairs.meshes}}
  again:
    stage: tcount
    in: {meshes: counted.summary}
