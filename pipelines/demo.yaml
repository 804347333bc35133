# The demo pipeline: armchair -> armless chair on procedural furniture.
# synth -> watertight -> sample -> fit -> normalize -> train (armless chairs)
# and classify (both) -> translate (full method and SDEdit) -> extract.
pipeline: demo
description: procedural furniture for the armchair -> armless chair translation
vars:
  count: 24
  seed: 1
  voxel: 0.0078125   # 1/128 of the frame; the paper's scale is 1/256
  points: 100000     # per kind (uniform, near surface); paper: 250000
  N: 300             # forward steps of the translation; paper: 500
  S: 150             # the structure guidance acts while t > S; paper: 250
  mesh_res: 128      # marching-cubes grid; paper: 256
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
    in: {samples: [samples_armchairs.samples, samples_armless.samples]}
    params: {subset: 12, steps_a: 1500, steps_b: 600, tv: 1, seed: "${seed}"}
  planes_chairs:
    stage: normalize
    in: {triplanes: triplanes_chairs.triplanes}
  # the diffusion model of the target domain (armchair -> armless chair)
  diffusion_armless:
    stage: train
    in: {planes: planes_chairs.planes}
    params: {domain: armless_chair, plane_mode: crossplane, batch_size: 4, lr: 0.001, steps: 1500, checkpoint_every: 100, samples: 2, seed: "${seed}"}
  # the time-dependent domain classifier that guides the translation
  classifier_chairs:
    stage: classify
    in: {planes: planes_chairs.planes}
    params: {domains: "armchair,armless_chair", t_max: 499, steps: 600, batch_size: 8, lr: 0.0003, ema_rate: 0.99, checkpoint_every: 200, seed: "${seed}"}
  # armchair -> armless chair on the test split: the full method and SDEdit (both guidances off)
  translate_full:
    stage: translate
    in: {planes: planes_chairs.planes, model: diffusion_armless.model, classifier: classifier_chairs.classifier}
    params: {source_domain: armchair, N: "${N}", S: "${S}", eta_str: 0.5, eta_cls: 1, batch_size: 5, seed: "${seed}"}
  translate_sdedit:
    stage: translate
    in: {planes: planes_chairs.planes, model: diffusion_armless.model, classifier: classifier_chairs.classifier}
    params: {source_domain: armchair, N: "${N}", S: "${S}", no_cls: true, no_spg: true, batch_size: 5, seed: "${seed}"}
  # meshes of the translations and of the source shapes' own triplanes (the reconstruction ceiling)
  meshes_full:   {stage: extract, in: {triplanes: translate_full.triplanes}, params: {resolution: "${mesh_res}", min_component: 0.01}}
  meshes_sdedit: {stage: extract, in: {triplanes: translate_sdedit.triplanes}, params: {resolution: "${mesh_res}", min_component: 0.01}}
  meshes_reconstruction:
    stage: extract
    in: {triplanes: triplanes_chairs.triplanes}
    params: {resolution: "${mesh_res}", split: test, min_component: 0.01}
