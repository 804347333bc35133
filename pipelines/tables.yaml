# The paper's tables on procedural furniture: all six directions
# (armchair <-> armless chair, chair <-> table, tall <-> short table) with the
# ablations (full, w/o cls, w/o spg, w/o both = SDEdit), the baselines
# (identity, reconstruction, retrieval), cross-plane vs concat diffusion
# models (Table 3) and the N and S sweeps of Fig. 10, into one report. Every size is
# a var, so `--set count=500 --set res=128 ...` scales the same file up.
pipeline: tables
description: every table of the paper on synth data
vars:
  count: 32          # shapes per domain (chair and table: per sub-kind)
  test: 0.5          # the test share: the sources and the target test sets
  seed: 1
  voxel: 0.0078125   # watertight and sample voxel (paper: 1/256)
  points: 100000     # occupancy points per kind (paper: 250000)
  res: 32            # triplane resolution R (paper: 128)
  channels: 4        # triplane channels C (paper: 32)
  fit_a: 1500        # fitting steps, stage A (decoder + subset)
  fit_b: 600         # fitting steps per shape, stage B
  subset: 12         # stage A's shapes
  train_steps: 1500  # diffusion training steps per model (paper: 200K on 4 GPUs)
  cls_steps: 600     # classifier training steps
  judge_steps: 300   # PointNet judge training steps
  N: 250             # forward steps (paper: 500)
  S: 125             # the structure term acts while t > S (paper: 250)
  mesh_res: 128      # marching-cubes grid (paper: 256)
  eval_points: 2048  # surface points per mesh in every metric (paper: 2048)
lists:
  # the six directions: source and target domains, their pair, the shapes whose synthetic counterparts are the ideal translations
  dirs:
    - {name: armchair_to_armless, src: armchair, tgt: armless_chair, pair: arms, cp: armchair}
    - {name: armless_to_armchair, src: armless_chair, tgt: armchair, pair: arms, cp: armchair}
    - {name: chair_to_table, src: chair, tgt: table, pair: furniture, cp: chair}
    - {name: table_to_chair, src: table, tgt: chair, pair: furniture, cp: chair}
    - {name: tall_to_short, src: table_tall, tgt: table_short, pair: tables, cp: table_tall}
    - {name: short_to_tall, src: table_short, tgt: table_tall, pair: tables, cp: table_tall}
  pairs:
    - {name: arms, a: armchair, b: armless_chair}
    - {name: furniture, a: chair, b: table}
    - {name: tables, a: table_tall, b: table_short}
steps:
  # ---- data: every domain, closed, sampled
  shapes:
    stage: synth
    matrix: {kind: [armchair, armless_chair, chair, table, table_tall, table_short]}
    params: {kind: "${matrix.kind}", count: "${count}", test_fraction: "${test}", seed: "${seed}", counterparts: true}
  tight:
    stage: watertight
    matrix: {kind: [armchair, armless_chair, chair, table, table_tall, table_short]}
    in: {meshes: "shapes@${matrix.kind}.meshes"}
    params: {voxel: "${voxel}"}
  tight_cp:
    stage: watertight
    matrix: {kind: [armchair, chair, table_tall]}
    in: {meshes: "shapes@${matrix.kind}.counterparts"}
    params: {voxel: "${voxel}"}
  samples:
    stage: sample
    matrix: {kind: [armchair, armless_chair, chair, table, table_tall, table_short]}
    in: {meshes: "tight@${matrix.kind}.meshes"}
    params: {uniform: "${points}", near_surface: "${points}", voxel: "${voxel}", seed: "${seed}"}
  # ---- per domain pair: one decoder, planes, the guiding classifier, the judge
  triplanes:
    stage: fit
    matrix: {pair: pairs}
    in: {samples: ["samples@${matrix.pair.a}.samples", "samples@${matrix.pair.b}.samples"]}
    params: {resolution: "${res}", channels: "${channels}", subset: "${subset}", steps_a: "${fit_a}", steps_b: "${fit_b}", tv: 1, seed: "${seed}"}
  planes:
    stage: normalize
    matrix: {pair: [arms, furniture, tables]}
    in: {triplanes: "triplanes@${matrix.pair}.triplanes"}
  classifier:
    stage: classify
    matrix: {pair: pairs}
    in: {planes: "planes@${matrix.pair}.planes"}
    params: {domains: "${matrix.pair.a},${matrix.pair.b}", t_max: 499, steps: "${cls_steps}", batch_size: 8, ema_rate: 0.99, checkpoint_every: 200, seed: "${seed}"}
  judge:
    stage: pointnet
    matrix: {pair: pairs}
    in: {meshes: ["tight@${matrix.pair.a}.meshes", "tight@${matrix.pair.b}.meshes"]}
    params: {steps: "${judge_steps}", points: 1024, seed: "${seed}"}
  recon:
    stage: extract
    matrix: {pair: [arms, furniture, tables]}
    in: {triplanes: "triplanes@${matrix.pair}.triplanes"}
    params: {resolution: "${mesh_res}", split: test, min_component: 0.01}
  # ---- one diffusion model per target domain and plane mode (Table 3: cross-plane vs concat)
  model:
    stage: train
    matrix:
      dom: [{name: armchair, pair: arms}, {name: armless_chair, pair: arms}, {name: chair, pair: furniture},
            {name: table, pair: furniture}, {name: table_tall, pair: tables}, {name: table_short, pair: tables}]
      mode: [crossplane, concat]
    in: {planes: "planes@${matrix.dom.pair}.planes"}
    params: {domain: "${matrix.dom}", plane_mode: "${matrix.mode}", batch_size: 4, lr: 0.001, steps: "${train_steps}", checkpoint_every: 100, samples: 0,
             seed: "${seed}"}
  # ---- the six directions, every ablation
  translate:
    stage: translate
    matrix:
      dir: dirs
      method: [full, no_cls, no_spg, sdedit]
    in: {planes: "planes@${matrix.dir.pair}.planes", model: "model@${matrix.dir.tgt}-crossplane.model", classifier: "classifier@${matrix.dir.pair}.classifier"}
    params: {source_domain: "${matrix.dir.src}", target_domain: "${matrix.dir.tgt}", method: "${matrix.method}", N: "${N}", S: "${S}", eta_str: 0.5, eta_cls: 1,
             batch_size: 8, seed: "${seed}"}
  translate_concat:
    stage: translate
    matrix: {dir: dirs}
    in: {planes: "planes@${matrix.dir.pair}.planes", model: "model@${matrix.dir.tgt}-concat.model", classifier: "classifier@${matrix.dir.pair}.classifier"}
    params: {source_domain: "${matrix.dir.src}", target_domain: "${matrix.dir.tgt}", N: "${N}", S: "${S}", eta_str: 0.5, eta_cls: 1, batch_size: 8, seed: "${seed}"}
  # Fig. 10: N (with S = N / 2) on armchair -> armless chair
  translate_sweep:
    stage: translate
    matrix:
      n: [{name: "100", N: 100, S: 50}, {name: "200", N: 200, S: 100}, {name: "300", N: 300, S: 150}, {name: "400", N: 400, S: 200}, {name: "500", N: 500, S: 250}]
      method: [full, sdedit]
    in: {planes: planes@arms.planes, model: model@armless_chair-crossplane.model, classifier: classifier@arms.classifier}
    params: {source_domain: armchair, target_domain: armless_chair, method: "${matrix.method}", N: "${matrix.n.N}", S: "${matrix.n.S}", eta_str: 0.5, eta_cls: 1,
             batch_size: 8, seed: "${seed}"}
  # Fig. 10: S at N = 500 (S >= N: no structure guidance)
  translate_ssweep:
    stage: translate
    matrix: {s: [{name: "100", S: 100}, {name: "200", S: 200}, {name: "300", S: 300}, {name: "400", S: 400}, {name: "500", S: 500}]}
    in: {planes: planes@arms.planes, model: model@armless_chair-crossplane.model, classifier: classifier@arms.classifier}
    params: {source_domain: armchair, target_domain: armless_chair, N: 500, S: "${matrix.s.S}", eta_str: 0.5, eta_cls: 1, batch_size: 8, seed: "${seed}"}
  meshes:
    stage: extract
    matrix: {dir: dirs, method: [full, no_cls, no_spg, sdedit]}
    in: {triplanes: "translate@${matrix.dir}-${matrix.method}.triplanes"}
    params: {resolution: "${mesh_res}", min_component: 0.01}
  meshes_concat:
    stage: extract
    matrix: {dir: dirs}
    in: {triplanes: "translate_concat@${matrix.dir}.triplanes"}
    params: {resolution: "${mesh_res}", min_component: 0.01}
  meshes_sweep:
    stage: extract
    matrix: {n: ["100", "200", "300", "400", "500"], method: [full, sdedit]}
    in: {triplanes: "translate_sweep@${matrix.n}-${matrix.method}.triplanes"}
    params: {resolution: "${mesh_res}", min_component: 0.01}
  meshes_ssweep:
    stage: extract
    matrix: {s: ["100", "200", "300", "400", "500"]}
    in: {triplanes: "translate_ssweep@${matrix.s}.triplanes"}
    params: {resolution: "${mesh_res}", min_component: 0.01}
  # ---- scores
  evaluate:
    stage: evaluate
    matrix: {dir: dirs, method: [full, no_cls, no_spg, sdedit]}
    in: {sources: "tight@${matrix.dir.src}.meshes", outputs: "meshes@${matrix.dir}-${matrix.method}.meshes", target: "tight@${matrix.dir.tgt}.meshes",
         counterparts: "tight_cp@${matrix.dir.cp}.meshes", judge: "judge@${matrix.dir.pair}.judge"}
    params: {method: "${matrix.method}", source_domain: "${matrix.dir.src}", target_domain: "${matrix.dir.tgt}", points: "${eval_points}", seed: "${seed}"}
  evaluate_concat:
    stage: evaluate
    matrix: {dir: dirs}
    in: {sources: "tight@${matrix.dir.src}.meshes", outputs: "meshes_concat@${matrix.dir}.meshes", target: "tight@${matrix.dir.tgt}.meshes",
         counterparts: "tight_cp@${matrix.dir.cp}.meshes", judge: "judge@${matrix.dir.pair}.judge"}
    params: {method: "full (concat)", source_domain: "${matrix.dir.src}", target_domain: "${matrix.dir.tgt}", points: "${eval_points}", seed: "${seed}"}
  evaluate_reconstruction:
    stage: evaluate
    matrix: {dir: dirs}
    in: {sources: "tight@${matrix.dir.src}.meshes", outputs: "recon@${matrix.dir.pair}.meshes", target: "tight@${matrix.dir.tgt}.meshes",
         counterparts: "tight_cp@${matrix.dir.cp}.meshes", judge: "judge@${matrix.dir.pair}.judge"}
    params: {method: reconstruction, source_domain: "${matrix.dir.src}", target_domain: "${matrix.dir.tgt}", points: "${eval_points}", seed: "${seed}"}
  baseline:
    stage: evaluate
    matrix: {dir: dirs, baseline: [identity, retrieval]}
    in: {sources: "tight@${matrix.dir.src}.meshes", target: "tight@${matrix.dir.tgt}.meshes", counterparts: "tight_cp@${matrix.dir.cp}.meshes",
         judge: "judge@${matrix.dir.pair}.judge"}
    params: {baseline: "${matrix.baseline}", source_domain: "${matrix.dir.src}", target_domain: "${matrix.dir.tgt}", points: "${eval_points}", seed: "${seed}"}
  evaluate_sweep:
    stage: evaluate
    matrix:
      n: [{name: "100", N: 100}, {name: "200", N: 200}, {name: "300", N: 300}, {name: "400", N: 400}, {name: "500", N: 500}]
      method: [full, sdedit]
    in: {sources: tight@armchair.meshes, outputs: "meshes_sweep@${matrix.n}-${matrix.method}.meshes", target: tight@armless_chair.meshes,
         counterparts: tight_cp@armchair.meshes, judge: judge@arms.judge}
    params: {method: "${matrix.method}", sweep: N, sweep_value: "${matrix.n.N}", source_domain: armchair, target_domain: armless_chair,
             points: "${eval_points}", seed: "${seed}"}
  evaluate_ssweep:
    stage: evaluate
    matrix: {s: [{name: "100", S: 100}, {name: "200", S: 200}, {name: "300", S: 300}, {name: "400", S: 400}, {name: "500", S: 500}]}
    in: {sources: tight@armchair.meshes, outputs: "meshes_ssweep@${matrix.s}.meshes", target: tight@armless_chair.meshes,
         counterparts: tight_cp@armchair.meshes, judge: judge@arms.judge}
    params: {method: full, sweep: S, sweep_value: "${matrix.s.S}", source_domain: armchair, target_domain: armless_chair,
             points: "${eval_points}", seed: "${seed}"}
  # ---- pictures and the report
  pictures:
    stage: render
    matrix: {dir: dirs}
    in: {meshes: ["tight@${matrix.dir.src}.meshes", "meshes@${matrix.dir}-full.meshes", "meshes@${matrix.dir}-sdedit.meshes", "recon@${matrix.dir.pair}.meshes",
                  "tight_cp@${matrix.dir.cp}.meshes"]}
    params: {columns: "input,translation,SDEdit,reconstruction,counterpart", split: test, domain: "${matrix.dir.src}", max_rows: 8}
  report:
    stage: report
    in: {evaluations: [baseline@*.evaluation, evaluate_reconstruction@*.evaluation, evaluate@*.evaluation, evaluate_concat@*.evaluation,
                       evaluate_sweep@*.evaluation, evaluate_ssweep@*.evaluation],
         images: [pictures@*.images]}
    params: {title: "trishift: the paper's tables on procedural furniture"}
