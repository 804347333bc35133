# The demo's chairs and models (the same steps, so the store shares them),
# translated armchair -> armless chair for
# N in {200, 300, 500} (S = N / 2, as the paper's N sweep) by the full
# method, without the classifier guidance, without the structure guidance
# and without both (SDEdit): the table in the README's translate section.
# Written out step by step until the runner has step matrices.
pipeline: translate-sweep
description: the N sweep and the guidance ablations of armchair -> armless chair on the demo chairs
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
  classifier_chairs:
    stage: classify
    in: {planes: planes_chairs.planes}
    params: {domains: "armchair,armless_chair", t_max: 499, steps: 600, batch_size: 8, lr: 0.0003, ema_rate: 0.99, checkpoint_every: 200, seed: "${seed}"}
  t200_full:
    stage: translate
    in: {planes: planes_chairs.planes, model: diffusion_armless.model, classifier: classifier_chairs.classifier}
    params: {source_domain: armchair, N: "200", S: 100, eta_str: 0.5, eta_cls: 1, batch_size: 5, seed: "${seed}"}
  t200_no_cls:
    stage: translate
    in: {planes: planes_chairs.planes, model: diffusion_armless.model, classifier: classifier_chairs.classifier}
    params: {source_domain: armchair, N: "200", S: 100, eta_str: 0.5, eta_cls: 1, no_cls: true, batch_size: 5, seed: "${seed}"}
  t200_no_spg:
    stage: translate
    in: {planes: planes_chairs.planes, model: diffusion_armless.model, classifier: classifier_chairs.classifier}
    params: {source_domain: armchair, N: "200", S: 100, eta_str: 0.5, eta_cls: 1, no_spg: true, batch_size: 5, seed: "${seed}"}
  t200_sdedit:
    stage: translate
    in: {planes: planes_chairs.planes, model: diffusion_armless.model, classifier: classifier_chairs.classifier}
    params: {source_domain: armchair, N: "200", S: 100, no_cls: true, no_spg: true, batch_size: 5, seed: "${seed}"}
  t300_full:
    stage: translate
    in: {planes: planes_chairs.planes, model: diffusion_armless.model, classifier: classifier_chairs.classifier}
    params: {source_domain: armchair, N: "300", S: 150, eta_str: 0.5, eta_cls: 1, batch_size: 5, seed: "${seed}"}
  t300_no_cls:
    stage: translate
    in: {planes: planes_chairs.planes, model: diffusion_armless.model, classifier: classifier_chairs.classifier}
    params: {source_domain: armchair, N: "300", S: 150, eta_str: 0.5, eta_cls: 1, no_cls: true, batch_size: 5, seed: "${seed}"}
  t300_no_spg:
    stage: translate
    in: {planes: planes_chairs.planes, model: diffusion_armless.model, classifier: classifier_chairs.classifier}
    params: {source_domain: armchair, N: "300", S: 150, eta_str: 0.5, eta_cls: 1, no_spg: true, batch_size: 5, seed: "${seed}"}
  t300_sdedit:
    stage: translate
    in: {planes: planes_chairs.planes, model: diffusion_armless.model, classifier: classifier_chairs.classifier}
    params: {source_domain: armchair, N: "300", S: 150, no_cls: true, no_spg: true, batch_size: 5, seed: "${seed}"}
  t500_full:
    stage: translate
    in: {planes: planes_chairs.planes, model: diffusion_armless.model, classifier: classifier_chairs.classifier}
    params: {source_domain: armchair, N: "500", S: 250, eta_str: 0.5, eta_cls: 1, batch_size: 5, seed: "${seed}"}
  t500_no_cls:
    stage: translate
    in: {planes: planes_chairs.planes, model: diffusion_armless.model, classifier: classifier_chairs.classifier}
    params: {source_domain: armchair, N: "500", S: 250, eta_str: 0.5, eta_cls: 1, no_cls: true, batch_size: 5, seed: "${seed}"}
  t500_no_spg:
    stage: translate
    in: {planes: planes_chairs.planes, model: diffusion_armless.model, classifier: classifier_chairs.classifier}
    params: {source_domain: armchair, N: "500", S: 250, eta_str: 0.5, eta_cls: 1, no_spg: true, batch_size: 5, seed: "${seed}"}
  t500_sdedit:
    stage: translate
    in: {planes: planes_chairs.planes, model: diffusion_armless.model, classifier: classifier_chairs.classifier}
    params: {source_domain: armchair, N: "500", S: 250, no_cls: true, no_spg: true, batch_size: 5, seed: "${seed}"}
