# The paper's experiments on ShapeNet (§6): the graph of tables.yaml on
# ShapeNetCore chairs (03001627) and tables (04379243), with the split lists
# LOGAN's authors published (one model id per line) and the paper's
# hyper-parameters. Set SHAPENET_DIR to the ShapeNetCore folder (v1 or v2)
# and SHAPENET_SPLITS to a folder with one sub-folder per domain pair:
#   arms/armchair_{train,test}.txt  arms/armless_chair_{train,test}.txt
#   furniture/chair_{train,test}.txt furniture/table_{train,test}.txt
#   tables/table_tall_{train,test}.txt tables/table_short_{train,test}.txt
# ShapeNet has no ideal translations, so there is no paired CD here.
pipeline: shapenet
description: the paper's tables on ShapeNet chairs and tables
vars:
  seed: 1
  voxel: 0.00390625  # 1/256 of the frame (ManifoldPlus-like closing at 256^3)
  points: 250000     # occupancy points per kind (paper: 250K uniform + 250K near the surface)
  res: 128           # triplane resolution R (paper)
  channels: 32       # triplane channels C (paper)
  fit_a: 100000      # stage A: decoder + the 200-shape subset
  fit_b: 2000        # stage B steps per shape
  subset: 200
  train_steps: 200000
  cls_steps: 100000
  judge_steps: 20000
  N: 500
  S: 250
  mesh_res: 256
  eval_points: 2048
sources:
  shapenet: {path: "${env.SHAPENET_DIR}", hash: stat}
  splits_arms: {path: "${env.SHAPENET_SPLITS}/arms", hash: content}
  splits_furniture: {path: "${env.SHAPENET_SPLITS}/furniture", hash: content}
  splits_tables: {path: "${env.SHAPENET_SPLITS}/tables", hash: content}
lists:
  pairs:
    - {name: arms, a: armchair, b: armless_chair}
    - {name: furniture, a: chair, b: table}
    - {name: tables, a: table_tall, b: table_short}
  dirs:
    - {name: armchair_to_armless, src: armchair, tgt: armless_chair, pair: arms}
    - {name: armless_to_armchair, src: armless_chair, tgt: armchair, pair: arms}
    - {name: chair_to_table, src: chair, tgt: table, pair: furniture}
    - {name: table_to_chair, src: table, tgt: chair, pair: furniture}
    - {name: tall_to_short, src: table_tall, tgt: table_short, pair: tables}
    - {name: short_to_tall, src: table_short, tgt: table_tall, pair: tables}
  doms:
    - {name: armchair, pair: arms}
    - {name: armless_chair, pair: arms}
    - {name: chair, pair: furniture}
    - {name: table, pair: furniture}
    - {name: table_tall, pair: tables}
    - {name: table_short, pair: tables}
steps:
  # ---- per domain pair: the listed shapes of both domains, closed, sampled, fitted with one decoder
  shapes:
    stage: import
    matrix: {pair: [arms, furniture, tables]}
    in: {meshes: sources.shapenet, splits: "sources.splits_${matrix.pair}"}
    params: {layout: auto}
  tight:
    stage: watertight
    matrix: {pair: [arms, furniture, tables]}
    in: {meshes: "shapes@${matrix.pair}.meshes"}
    params: {voxel: "${voxel}"}
  samples:
    stage: sample
    matrix: {pair: [arms, furniture, tables]}
    in: {meshes: "tight@${matrix.pair}.meshes"}
    params: {uniform: "${points}", near_surface: "${points}", voxel: "${voxel}", seed: "${seed}"}
  triplanes:
    stage: fit
    matrix: {pair: [arms, furniture, tables]}
    in: {samples: ["samples@${matrix.pair}.samples"]}
    params: {resolution: "${res}", channels: "${channels}", subset: "${subset}", steps_a: "${fit_a}", steps_b: "${fit_b}", tv: 1, seed: "${seed}"}
  planes:
    stage: normalize
    matrix: {pair: [arms, furniture, tables]}
    in: {triplanes: "triplanes@${matrix.pair}.triplanes"}
  classifier:
    stage: classify
    matrix: {pair: pairs}
    in: {planes: "planes@${matrix.pair}.planes"}
    params: {domains: "${matrix.pair.a},${matrix.pair.b}", t_max: 499, steps: "${cls_steps}", batch_size: 16, seed: "${seed}"}
  judge:
    stage: pointnet
    matrix: {pair: pairs}
    in: {meshes: ["tight@${matrix.pair}.meshes"]}
    params: {domains: "${matrix.pair.a},${matrix.pair.b}", steps: "${judge_steps}", points: 2048, batch_size: 32, seed: "${seed}"}
  recon:
    stage: extract
    matrix: {pair: [arms, furniture, tables]}
    in: {triplanes: "triplanes@${matrix.pair}.triplanes"}
    params: {resolution: "${mesh_res}", split: test, min_component: 0.01}
  model:
    stage: train
    matrix: {dom: doms, mode: [crossplane, concat]}
    in: {planes: "planes@${matrix.dom.pair}.planes"}
    params: {domain: "${matrix.dom}", plane_mode: "${matrix.mode}", model_channels: 128, channel_mult: "1,2,2,2", num_res_blocks: 2, attention_resolutions: "16,8",
             batch_size: 32, lr: 0.0001, steps: "${train_steps}", checkpoint_every: 2000, samples: 0, seed: "${seed}"}
  # ---- the six directions, every ablation, cross-plane vs concat
  translate:
    stage: translate
    matrix: {dir: dirs, method: [full, no_cls, no_spg, sdedit]}
    in: {planes: "planes@${matrix.dir.pair}.planes", model: "model@${matrix.dir.tgt}-crossplane.model", classifier: "classifier@${matrix.dir.pair}.classifier"}
    params: {source_domain: "${matrix.dir.src}", target_domain: "${matrix.dir.tgt}", method: "${matrix.method}", N: "${N}", S: "${S}", batch_size: 16, seed: "${seed}"}
  translate_concat:
    stage: translate
    matrix: {dir: dirs}
    in: {planes: "planes@${matrix.dir.pair}.planes", model: "model@${matrix.dir.tgt}-concat.model", classifier: "classifier@${matrix.dir.pair}.classifier"}
    params: {source_domain: "${matrix.dir.src}", target_domain: "${matrix.dir.tgt}", N: "${N}", S: "${S}", batch_size: 16, seed: "${seed}"}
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
  evaluate:
    stage: evaluate
    matrix: {dir: dirs, method: [full, no_cls, no_spg, sdedit]}
    in: {sources: "tight@${matrix.dir.pair}.meshes", outputs: "meshes@${matrix.dir}-${matrix.method}.meshes", target: "tight@${matrix.dir.pair}.meshes",
         judge: "judge@${matrix.dir.pair}.judge"}
    params: {method: "${matrix.method}", source_domain: "${matrix.dir.src}", target_domain: "${matrix.dir.tgt}", points: "${eval_points}", seed: "${seed}"}
  evaluate_concat:
    stage: evaluate
    matrix: {dir: dirs}
    in: {sources: "tight@${matrix.dir.pair}.meshes", outputs: "meshes_concat@${matrix.dir}.meshes", target: "tight@${matrix.dir.pair}.meshes",
         judge: "judge@${matrix.dir.pair}.judge"}
    params: {method: "full (concat)", source_domain: "${matrix.dir.src}", target_domain: "${matrix.dir.tgt}", points: "${eval_points}", seed: "${seed}"}
  evaluate_reconstruction:
    stage: evaluate
    matrix: {dir: dirs}
    in: {sources: "tight@${matrix.dir.pair}.meshes", outputs: "recon@${matrix.dir.pair}.meshes", target: "tight@${matrix.dir.pair}.meshes",
         judge: "judge@${matrix.dir.pair}.judge"}
    params: {method: reconstruction, source_domain: "${matrix.dir.src}", target_domain: "${matrix.dir.tgt}", points: "${eval_points}", seed: "${seed}"}
  baseline:
    stage: evaluate
    matrix: {dir: dirs, baseline: [identity, retrieval]}
    in: {sources: "tight@${matrix.dir.pair}.meshes", target: "tight@${matrix.dir.pair}.meshes", judge: "judge@${matrix.dir.pair}.judge"}
    params: {baseline: "${matrix.baseline}", source_domain: "${matrix.dir.src}", target_domain: "${matrix.dir.tgt}", points: "${eval_points}", seed: "${seed}"}
  pictures:
    stage: render
    matrix: {dir: dirs}
    in: {meshes: ["tight@${matrix.dir.pair}.meshes", "meshes@${matrix.dir}-full.meshes", "meshes@${matrix.dir}-sdedit.meshes", "recon@${matrix.dir.pair}.meshes"]}
    params: {columns: "input,translation,SDEdit,reconstruction", split: test, domain: "${matrix.dir.src}", max_rows: 8}
  report:
    stage: report
    in: {evaluations: [baseline@*.evaluation, evaluate_reconstruction@*.evaluation, evaluate@*.evaluation, evaluate_concat@*.evaluation],
         images: [pictures@*.images]}
    params: {title: "trishift: the paper's tables on ShapeNet"}
