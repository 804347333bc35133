# The demo pipeline: armchair -> armless chair on procedural furniture, end
# to end: synth -> watertight -> sample -> fit -> normalize -> train (armless
# chairs, with 48 more) and classify (both, with 48 more chairs per domain) -> translate (the full method and its
# ablations) -> extract -> pointnet (the judge) -> evaluate (with the
# identity, reconstruction and retrieval baselines) -> render -> report.
pipeline: demo
description: procedural furniture for the armchair -> armless chair translation
vars:
  count: 32          # shapes per chair domain
  test: 0.5          # half of them are test shapes: 16 sources and 16 target test shapes
  seed: 1
  voxel: 0.0078125   # 1/128 of the frame; the paper's scale is 1/256
  points: 100000     # per kind (uniform, near surface); paper: 250000
  N: 150             # forward steps of the translation; paper: 500
  S: 75              # the structure guidance acts while t > S; paper: 250
  N_retry: 250       # the retry of the results the acceptance judge finds invalid: N and S (at 150 or 200 it fixed none; docs/findings.md)
  S_retry: 125       # (the retry is one more translate step: first -> meshes_first -> accept_first -> translate)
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
steps:
  armchairs:
    stage: synth
    params: {kind: armchair, count: "${count}", test_fraction: "${test}", seed: "${seed}", counterparts: true}
  armless:
    stage: synth
    params: {kind: armless_chair, count: "${count}", test_fraction: "${test}", seed: "${seed}"}
  tight_armchairs: {stage: watertight, in: {meshes: armchairs.meshes}, params: {voxel: "${voxel}"}}
  tight_armless:   {stage: watertight, in: {meshes: armless.meshes}, params: {voxel: "${voxel}"}}
  # the ideal translations synth knows (each armchair without its arms), closed like the rest
  tight_counterparts: {stage: watertight, in: {meshes: armchairs.counterparts}, params: {voxel: "${voxel}"}}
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
  # training draws t < N, the steps the translations run (focus_t follows N). It learns the
  # 16 armless training chairs and the classifier's 48 more (extra): a model of 16 reproduces
  # them and pulls every armchair onto one, so the classifier changed nothing; of 64 it
  # generalises and the classifier's guidance does the translating (docs/findings.md). Its
  # samples start from 0.8 times their noise draw: more often whole, nearer the test chairs
  diffusion_armless:
    stage: train
    in: {planes: planes_chairs.planes, extra: planes_more.planes}
    params: {domain: armless_chair, plane_mode: crossplane, prediction: x0, mirror: true, focus_t: "${N}", focus_fraction: 0.5,
             batch_size: 4, lr: 0.001, steps: "${train_steps}", checkpoint_every: 100,
             samples: "${train_samples}", sample_steps: 100, sample_temperature: 0.8,
             sample_guidance: 0.5, sample_guidance_t_min: "${N}", seed: "${seed}"}
  # more chairs (another seed, so none is a demo shape), fitted to the demo's decoder and normalized
  # with its statistics: the classifier trains on both domains', the diffusion model on the armless
  # ones; no test shape is among them. Labels are free: with them the classifier's held-out accuracy
  # is 0.95 / 0.91 (t < 100 / 100-150), on its 32 shapes 0.60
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
  generated:
    stage: extract
    in: {model: diffusion_armless.model}
    params: {resolution: "${mesh_res}"}
  evaluate_generation:
    stage: evaluate
    in: {outputs: generated.meshes, target: tight_armless.meshes, judge: judge.judge}
    params: {mode: generation, method: "generation (samples)", points: "${eval_points}", seed: "${seed}"}
  # the generation row's reference: the target's training shapes as the samples, what a model that gives back its training set scores
  evaluate_training_shapes:
    stage: evaluate
    in: {target: tight_armless.meshes, judge: judge.judge}
    params: {mode: generation, baseline: training, method: "training shapes (a model that gives them back)", points: "${eval_points}", seed: "${seed}"}
  pictures_generated:
    stage: render
    in: {meshes: [generated.meshes]}
    params: {columns: "unconditional sample", split: all, max_rows: 8}
  # armchair -> armless chair on the test split: the full method and its ablations (sdedit: both guidances off);
  # the classifier reads the model's x0 estimate (cls_input x0): its gradient on the noisy planes kept arms (docs/findings.md)
  first:
    stage: translate
    matrix: {method: [full, no_cls, no_spg, sdedit]}
    in: {planes: planes_chairs.planes, model: diffusion_armless.model, classifier: classifier_chairs.classifier}
    params: {source_domain: armchair, method: "${matrix.method}", N: "${N}", S: "${S}", eta_str: 0.5, eta_cls: "${eta_cls}", cls_input: x0, sampler: ddim, steps: "${translate_steps}", batch_size: 8, seed: "${seed}"}
  meshes_first:
    stage: extract
    matrix: {method: [full, no_cls, no_spg, sdedit]}
    in: {triplanes: "first@${matrix.method}.triplanes"}
    params: {resolution: "${mesh_res}", min_component: 0.01}
  accept_first:
    stage: evaluate
    matrix: {method: [full, no_cls, no_spg, sdedit]}
    in: {sources: tight_armchairs.meshes, outputs: "meshes_first@${matrix.method}.meshes", target: tight_armless.meshes, judge: judge_accept.judge}
    params: {method: "${matrix.method}", source_domain: armchair, points: "${eval_points}", bootstrap: 0, seed: "${seed}"}
  translate:
    stage: translate
    matrix: {method: [full, no_cls, no_spg, sdedit]}
    in: {planes: planes_chairs.planes, model: diffusion_armless.model, classifier: classifier_chairs.classifier,
         previous: "first@${matrix.method}.triplanes", verdicts: "accept_first@${matrix.method}.evaluation"}
    params: {source_domain: armchair, method: "${matrix.method}", N: "${N_retry}", S: "${S_retry}", eta_str: 0.5, eta_cls: "${eta_cls}", cls_input: x0, sampler: ddim, steps: "${translate_steps}", batch_size: 8, seed: "${seed}"}
  meshes:
    stage: extract
    matrix: {method: [full, no_cls, no_spg, sdedit]}
    in: {triplanes: "translate@${matrix.method}.triplanes"}
    params: {resolution: "${mesh_res}", min_component: 0.01}
  # the source shapes' own triplanes decoded: the ceiling of what the representation keeps
  meshes_reconstruction:
    stage: extract
    in: {triplanes: triplanes_chairs.triplanes}
    params: {resolution: "${mesh_res}", split: test, min_component: 0.01}
  # the acceptance judge of the retry: PointNet on both chair domains, its own seed (the final judge never decides)
  judge_accept:
    stage: pointnet
    in: {meshes: [tight_armchairs.meshes, tight_armless.meshes]}
    params: {steps: "${judge_steps}", points: "${judge_points}", seed: 2}
  # the judge: PointNet on both chair domains
  judge:
    stage: pointnet
    in: {meshes: [tight_armchairs.meshes, tight_armless.meshes]}
    params: {steps: "${judge_steps}", points: "${judge_points}", seed: "${seed}"}
  evaluate:
    stage: evaluate
    matrix: {method: [full, no_cls, no_spg, sdedit]}
    in: {sources: tight_armchairs.meshes, outputs: "meshes@${matrix.method}.meshes", target: tight_armless.meshes,
         counterparts: tight_counterparts.meshes, judge: judge.judge}
    params: {method: "${matrix.method}", source_domain: armchair, points: "${eval_points}", seed: "${seed}"}
  evaluate_reconstruction:
    stage: evaluate
    in: {sources: tight_armchairs.meshes, outputs: meshes_reconstruction.meshes, target: tight_armless.meshes,
         counterparts: tight_counterparts.meshes, judge: judge.judge}
    params: {method: reconstruction, source_domain: armchair, points: "${eval_points}", seed: "${seed}"}
  baseline:
    stage: evaluate
    matrix: {baseline: [identity, retrieval]}
    in: {sources: tight_armchairs.meshes, target: tight_armless.meshes, counterparts: tight_counterparts.meshes, judge: judge.judge}
    params: {baseline: "${matrix.baseline}", source_domain: armchair, points: "${eval_points}", seed: "${seed}"}
  pictures:
    stage: render
    in: {meshes: [tight_armchairs.meshes, meshes@full.meshes, meshes@sdedit.meshes, meshes_reconstruction.meshes, tight_counterparts.meshes]}
    params: {columns: "input,translation,SDEdit,reconstruction,counterpart", split: test, domain: armchair, max_rows: 8}
  report:
    stage: report
    in: {evaluations: [baseline@identity.evaluation, evaluate_reconstruction.evaluation, evaluate@*.evaluation, baseline@retrieval.evaluation,
                       evaluate_generation.evaluation, evaluate_training_shapes.evaluation],
         images: [pictures.images, pictures_generated.images], models: [diffusion_armless.model]}
    params: {title: "trishift demo: armchair -> armless chair"}
