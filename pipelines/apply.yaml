# Apply the demo's trained models to your own meshes (armchairs -> armless
# chairs):
#   bin/trishift run pipelines/apply.yaml --set meshes=/abs/path/to/folder --threads $(nproc)
# The folder's meshes (OBJ, PLY, OFF, STL; y up and the front found unless up/front are
# set) are imported, closed and sampled, fitted to the demo's decoder (stage B
# only), normalized with the demo's statistics, translated by the demo's
# diffusion model and classifier, meshed, drawn as input | translation and
# evaluated against the demo's armless chairs by the demo's judge. The steps
# that train (synth -> fit, normalize, train, classify with its more chairs, the judge) are the
# demo's, with its vars, so after `make demo` they all come from the store and
# nothing is retrained; change a var and they are trained for that var. A
# relative `meshes` path is taken from this file's folder.
pipeline: apply
description: the demo's models applied to a folder of meshes
vars:
  meshes: ""         # the folder of your meshes (--set meshes=DIR)
  up: y              # your meshes' up and front axes (import's up, front)
  front: auto
  user_domain: armchair
  count: 32          # shapes per chair domain
  test: 0.5          # half of them are test shapes: 16 sources and 16 target test shapes
  seed: 1
  voxel: 0.0078125   # 1/128 of the frame; the paper's scale is 1/256
  points: 100000     # per kind (uniform, near surface); paper: 250000
  N: 150             # forward steps of the translation; paper: 500
  S: 75              # the structure guidance acts while t > S; paper: 250
  translate_steps: 50 # DDIM (deterministic) steps over [0, N): valid success 0.81 and paired CD 0.0047 against DDPM's 0.75 / 0.0069 (docs/findings.md)
  eta_cls: 2         # the classifier's weight: with the model of 64 chairs, valid success 0.94 against 0.81 at 1 and 0.75 at 0.25 (w/o cls 0.63; docs/findings.md)
  mesh_res: 128      # marching-cubes grid; paper: 256
  subset: 12         # fit's stage A shapes (paper: 200)
  fit_a: 1500        # fit steps: stage A (decoder + subset) and per shape in stage B
  fit_b: 400
  train_steps: 2500  # diffusion training steps (paper: 200K on four GPUs)
  train_samples: 16  # unconditional samples, meshed and scored (the generation row): as many as the target test shapes, so COV can reach 1
  cls_steps: 600     # classifier training steps
  cls_more: 48       # more chairs per domain for the classifier and the diffusion model (all training shapes)
  cls_seed: 2        # their synth seed: another seed than the demo's, so none of them is a demo shape
  cls_points: 50000  # their occupancy samples per kind
  judge_steps: 300   # PointNet judge training steps
  judge_points: 1024 # surface points per cloud the judge trains on
  eval_points: 2048  # surface points per mesh in every metric (paper: 2048)
sources:
  user: {path: "${meshes}", hash: content}
steps:
  # --- the demo's trained steps, verbatim (keep them equal to pipelines/demo.yaml's; test_demo.sh checks they are cached) ---
  armchairs:
    stage: synth
    params: {kind: armchair, count: "${count}", test_fraction: "${test}", seed: "${seed}", counterparts: true}
  armless:
    stage: synth
    params: {kind: armless_chair, count: "${count}", test_fraction: "${test}", seed: "${seed}"}
  tight_armchairs: {stage: watertight, in: {meshes: armchairs.meshes}, params: {voxel: "${voxel}"}}
  tight_armless:   {stage: watertight, in: {meshes: armless.meshes}, params: {voxel: "${voxel}"}}
  # the ideal translations synth knows (each armchair without its arms), closed like the rest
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
    params: {subset: "${subset}", steps_a: "${fit_a}", steps_b: "${fit_b}", tv: 3, init_std: 0, feature_noise: 0.02, lr_schedule: cosine, seed: "${seed}"}
  planes_chairs:
    stage: normalize
    in: {triplanes: triplanes_chairs.triplanes}
  # the diffusion model of the target domain (armchair -> armless chair); half of its
  # training draws t < N, the steps the translations run (focus_t follows N); the 16 armless
  # training chairs and the 48 more (extra)
  diffusion_armless:
    stage: train
    in: {planes: planes_chairs.planes, extra: planes_more.planes}
    params: {domain: armless_chair, plane_mode: crossplane, prediction: x0, mirror: true, focus_t: "${N}", focus_fraction: 0.5,
             batch_size: 4, lr: 0.001, steps: "${train_steps}", checkpoint_every: 100,
             samples: "${train_samples}", sample_steps: 100, sample_temperature: 0.8,
             sample_guidance: 0.5, sample_guidance_t_min: "${N}", seed: "${seed}"}
  # more chairs (another seed, so none is a demo shape), fitted to the demo's decoder and normalized
  # with its statistics: the classifier trains on both domains', the diffusion model on the armless
  # ones. Labels are free: with them the classifier's held-out accuracy is 0.95 / 0.91 (t < 100 / 100-150)
  more_armchairs: {stage: synth, params: {kind: armchair, count: "${cls_more}", test_fraction: 0, seed: "${cls_seed}"}}
  more_armless:   {stage: synth, params: {kind: armless_chair, count: "${cls_more}", test_fraction: 0, seed: "${cls_seed}"}}
  tight_more_armchairs: {stage: watertight, in: {meshes: more_armchairs.meshes}, params: {voxel: "${voxel}"}}
  tight_more_armless:   {stage: watertight, in: {meshes: more_armless.meshes}, params: {voxel: "${voxel}"}}
  samples_more_armchairs:
    stage: sample
    in: {meshes: tight_more_armchairs.meshes}
    params: {uniform: "${cls_points}", near_surface: "${cls_points}", voxel: "${voxel}", seed: "${seed}"}
  samples_more_armless:
    stage: sample
    in: {meshes: tight_more_armless.meshes}
    params: {uniform: "${cls_points}", near_surface: "${cls_points}", voxel: "${voxel}", seed: "${seed}"}
  triplanes_more:
    stage: fit
    in: {samples: [samples_more_armchairs.samples, samples_more_armless.samples], decoder: triplanes_chairs.triplanes}
    params: {steps_b: "${fit_b}", tv: 3, init_std: 0, feature_noise: 0.02, lr_schedule: cosine, seed: "${seed}"}
  planes_more:
    stage: normalize
    in: {triplanes: triplanes_more.triplanes, stats: planes_chairs.planes}
  # the time-dependent domain classifier that guides the translation
  classifier_chairs:
    stage: classify
    in: {planes: planes_chairs.planes, extra: planes_more.planes}
    params: {domains: "armchair,armless_chair", t_max: "${N}", mirror: true, steps: "${cls_steps}", batch_size: 8, lr: 0.0003, ema_rate: 0.99, checkpoint_every: 200, seed: "${seed}"}
  # can the target model generate its own domain? its unconditional samples, meshed, scored and shown
  judge:
    stage: pointnet
    in: {meshes: [tight_armchairs.meshes, tight_armless.meshes]}
    params: {steps: "${judge_steps}", points: "${judge_points}", seed: "${seed}"}
  # --- your meshes ---
  user_meshes:
    stage: import
    in: {meshes: sources.user}
    params: {domain: "${user_domain}", up: "${up}", front: "${front}"}
  tight_user: {stage: watertight, in: {meshes: user_meshes.meshes}, params: {voxel: "${voxel}"}}
  samples_user:
    stage: sample
    in: {meshes: tight_user.meshes}
    params: {uniform: "${points}", near_surface: "${points}", voxel: "${voxel}", seed: "${seed}"}
  # stage B only: each shape fitted to the demo's frozen decoder
  triplanes_user:
    stage: fit
    in: {samples: [samples_user.samples], decoder: triplanes_chairs.triplanes}
    params: {steps_b: "${fit_b}", tv: 3, init_std: 0, feature_noise: 0.02, lr_schedule: cosine, seed: "${seed}"}
  planes_user:
    stage: normalize
    in: {triplanes: triplanes_user.triplanes, stats: planes_chairs.planes}
  translate_user:
    stage: translate
    in: {planes: planes_user.planes, model: diffusion_armless.model, classifier: classifier_chairs.classifier}
    params: {source_domain: "${user_domain}", split: all, method: full, N: "${N}", S: "${S}", eta_str: 0.5, eta_cls: "${eta_cls}", cls_input: x0, sampler: ddim, steps: "${translate_steps}", batch_size: 8, seed: "${seed}"}
  meshes_user:
    stage: extract
    in: {triplanes: translate_user.triplanes}
    params: {resolution: "${mesh_res}", min_component: 0.01}
  pictures_user:
    stage: render
    in: {meshes: [tight_user.meshes, meshes_user.meshes]}
    params: {columns: "your mesh,translation", split: all, max_rows: 8}
  evaluate_user:
    stage: evaluate
    in: {sources: tight_user.meshes, outputs: meshes_user.meshes, target: tight_armless.meshes, judge: judge.judge}
    params: {method: full, source_split: all, source_domain: "${user_domain}", points: "${eval_points}", seed: "${seed}"}
  report:
    stage: report
    in: {evaluations: [evaluate_user.evaluation], images: [pictures_user.images]}
    params: {title: "trishift: the demo's models on your meshes"}
