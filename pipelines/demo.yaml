# The demo pipeline: what exists so far, grown stage by stage.
pipeline: demo
description: procedural furniture for the armchair -> armless chair translation
vars:
  count: 24
  seed: 1
steps:
  armchairs:
    stage: synth
    params: {kind: armchair, count: "${count}", seed: "${seed}", counterparts: true}
  armless:
    stage: synth
    params: {kind: armless_chair, count: "${count}", seed: "${seed}"}
  tables:
    stage: synth
    params: {kind: table, count: 12, seed: "${seed}", counterparts: true}
