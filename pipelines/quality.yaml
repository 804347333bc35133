# The quality pipeline: the demo's graph (armchair -> armless chair on
# procedural furniture, the full method, its ablations, the baselines, the
# generation row and the report) at the sizes that show the method clearly:
# three times the shapes, 5x the diffusion training and the classifier's, and
# two retry passes: a result a second PointNet judge finds invalid is translated
# again with more noise (docs/findings.md). About 80 minutes on two cores, the
# sum of its steps' times (2026-12-22); every size is a var (--set).
pipeline: quality
description: procedural furniture for the armchair -> armless chair translation, at the sizes that show the method
vars:
  count: 96          # shapes per chair domain
  test: 0.5          # 48 sources and 48 target test shapes
  seed: 1
  voxel: 0.0078125   # 1/128 of the frame; the paper's scale is 1/256
  points: 100000     # per kind (uniform, near surface); paper: 250000
  N: 300             # forward steps of the first pass (SDEdit's valid success 0.58 at N 150, 0.88 at 300, one seed; paper: N 500)
  S: 150             # the structure guidance acts while t > S (paper: 250)
  N_second: 350      # the first retry, for the results the acceptance judge finds invalid (S = N / 2)
  S_second: 175
  N_third: 400       # the second retry
  S_third: 200
  focus_t: 150       # the denoiser trains half its draws below this t, and the classifier trains on t up to it (at 300 its gradient kept more arms)
  eta_cls: 2         # the classifier's weight: valid success 1.00 against 0.98 at 0.25 (2026-12-24; docs/findings.md); as the demo's
  eta_str: 0.25      # the structure term's weight: valid success 0.875 against 0.854 at 0.5 and at 0.125 (one shape of 48; docs/findings.md)
  mesh_res: 128      # marching-cubes grid; paper: 256
  subset: 24         # fit's stage A shapes (paper: 200)
  fit_a: 2000        # fit steps: stage A (decoder + subset) and per shape in stage B
  fit_b: 400
  train_steps: 8000  # diffusion training steps (paper: 200K on four GPUs)
  train_samples: 16  # unconditional samples drawn after training: meshed and scored (the generation row)
  cls_steps: 2000    # classifier training steps
  judge_steps: 600   # PointNet judge training steps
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
  # the diffusion model of the target domain (armchair -> armless chair)
  diffusion_armless:
    stage: train
    in: {planes: planes_chairs.planes}
    params: {domain: armless_chair, plane_mode: crossplane, prediction: x0, mirror: true, focus_t: "${focus_t}", focus_fraction: 0.5,
             batch_size: 4, lr: 0.001, steps: "${train_steps}", checkpoint_every: 100,
             samples: "${train_samples}", sample_steps: 100, seed: "${seed}"}
  # the time-dependent domain classifier that guides the translation
  classifier_chairs:
    stage: classify
    in: {planes: planes_chairs.planes}
    params: {domains: "armchair,armless_chair", t_max: "${focus_t}", mirror: true, steps: "${cls_steps}", batch_size: 8, lr: 0.0003, ema_rate: 0.99, checkpoint_every: 200, seed: "${seed}"}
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
    params: {columns: "unconditional sample", split: all, max_rows: 16}
  # armchair -> armless chair on the test split: the full method and its ablations (sdedit: both guidances off);
  # the classifier reads the model's x0 estimate (cls_input x0): its gradient on the noisy planes kept arms (docs/findings.md).
  # Three passes: N 300; the results the acceptance judge (judge_accept, a PointNet of its own seed; the final
  # evaluation's judge never decides) finds invalid again at N 350, then 400; the valid ones are kept bit for bit.
  first:
    stage: translate
    matrix: {method: [full, no_cls, no_spg, sdedit]}
    in: {planes: planes_chairs.planes, model: diffusion_armless.model, classifier: classifier_chairs.classifier}
    params: {source_domain: armchair, method: "${matrix.method}", N: "${N}", S: "${S}", eta_str: "${eta_str}", eta_cls: "${eta_cls}", cls_input: x0, batch_size: 8, seed: "${seed}"}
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
  second:
    stage: translate
    matrix: {method: [full, no_cls, no_spg, sdedit]}
    in: {planes: planes_chairs.planes, model: diffusion_armless.model, classifier: classifier_chairs.classifier,
         previous: "first@${matrix.method}.triplanes", verdicts: "accept_first@${matrix.method}.evaluation"}
    params: {source_domain: armchair, method: "${matrix.method}", N: "${N_second}", S: "${S_second}", eta_str: "${eta_str}", eta_cls: "${eta_cls}", cls_input: x0, batch_size: 8, seed: "${seed}"}
  meshes_second:
    stage: extract
    matrix: {method: [full, no_cls, no_spg, sdedit]}
    in: {triplanes: "second@${matrix.method}.triplanes"}
    params: {resolution: "${mesh_res}", min_component: 0.01}
  accept_second:
    stage: evaluate
    matrix: {method: [full, no_cls, no_spg, sdedit]}
    in: {sources: tight_armchairs.meshes, outputs: "meshes_second@${matrix.method}.meshes", target: tight_armless.meshes, judge: judge_accept.judge}
    params: {method: "${matrix.method}", source_domain: armchair, points: "${eval_points}", bootstrap: 0, seed: "${seed}"}
  translate:
    stage: translate
    matrix: {method: [full, no_cls, no_spg, sdedit]}
    in: {planes: planes_chairs.planes, model: diffusion_armless.model, classifier: classifier_chairs.classifier,
         previous: "second@${matrix.method}.triplanes", verdicts: "accept_second@${matrix.method}.evaluation"}
    params: {source_domain: armchair, method: "${matrix.method}", N: "${N_third}", S: "${S_third}", eta_str: "${eta_str}", eta_cls: "${eta_cls}", cls_input: x0, batch_size: 8, seed: "${seed}"}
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
  # the acceptance judge of the retries: PointNet on both chair domains, its own seed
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
    params: {columns: "input,translation,SDEdit,reconstruction,counterpart", split: test, domain: armchair, max_rows: 16}
  report:
    stage: report
    in: {evaluations: [baseline@identity.evaluation, evaluate_reconstruction.evaluation, evaluate@*.evaluation, baseline@retrieval.evaluation,
                       evaluate_generation.evaluation, evaluate_training_shapes.evaluation],
         images: [pictures.images, pictures_generated.images], models: [diffusion_armless.model]}
    params: {title: "trishift quality: armchair -> armless chair"}
