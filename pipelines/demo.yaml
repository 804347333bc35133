# The demo pipeline: what exists so far, grown stage by stage.
# Procedural furniture -> closed meshes -> occupancy samples for the
# armchair -> armless chair translation (and tables for chair <-> table).
pipeline: demo
description: procedural furniture for the armchair -> armless chair translation
vars:
  count: 24
  seed: 1
  voxel: 0.0078125   # 1/128 of the frame; the paper's scale is 1/256
  points: 100000     # per kind (uniform, near surface); paper: 250000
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
  tight_armchairs: {stage: watertight, in: {meshes: armchairs.meshes}, params: {voxel: "${voxel}"}}
  tight_armless:   {stage: watertight, in: {meshes: armless.meshes}, params: {voxel: "${voxel}"}}
  samples_armchairs:
    stage: sample
    in: {meshes: tight_armchairs.meshes}
    params: {uniform: "${points}", near_surface: "${points}", voxel: "${voxel}", seed: "${seed}"}
  samples_armless:
    stage: sample
    in: {meshes: tight_armless.meshes}
    params: {uniform: "${points}", near_surface: "${points}", voxel: "${voxel}", seed: "${seed}"}
  # one decoder for both chair domains: stage A draws its subset from both
  triplanes_chairs:
    stage: fit
    in: {samples: samples_armchairs.samples, samples2: samples_armless.samples}
    params: {subset: 12, steps_a: 1500, steps_b: 600, tv: 1, seed: "${seed}"}
  planes_chairs:
    stage: normalize
    in: {triplanes: triplanes_chairs.triplanes}
  # the diffusion model of the target domain (armchair -> armless chair)
  diffusion_armless:
    stage: train
    in: {planes: planes_chairs.planes}
    params: {domain: armless_chair, plane_mode: crossplane, batch_size: 4, lr: 0.001, steps: 200, checkpoint_every: 50, samples: 2, seed: "${seed}"}
