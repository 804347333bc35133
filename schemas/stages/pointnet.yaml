stage: pointnet
version: 1
summary: >-
  The judge of translations (paper §6.2: a PointNet trained on the shapes of
  every domain, one class per domain): PointNet on area-weighted surface
  points of each mesh, cross-entropy, Adam, EMA, checkpoints every
  checkpoint_every steps and on SIGINT/SIGTERM in the loop train uses, so
  a resumed run ends with the uninterrupted run's bytes. Each training shape
  has `draws` clouds of `points` points (seeded); held-out accuracy and the
  confusion matrix (EMA weights) on the eval_split's evaluation clouds (the
  ones evaluate scores) go to accuracy.tsv, confusion.tsv and the metrics.
resumable: true
thread_dependent: true
ranks: true
inputs:
  meshes: {kind: meshset, list: true, doc: "meshsets of every domain to tell apart ([a.meshes, b.meshes])"}
outputs:
  judge: {kind: judge}
params:
  domains: {type: string, default: "", doc: "comma-separated domains in label order (empty: every domain of the meshsets, in order of first appearance)"}
  split: {type: string, default: train, doc: "the split to train on (all: every shape)"}
  eval_split: {type: string, default: test, doc: "the split of the held-out accuracy (the training split when it has no shape)"}
  points: {type: int, default: 2048, min: 16, max: 1000000, doc: "surface points per cloud (paper: 2048)"}
  draws: {type: int, default: 4, min: 1, max: 1000, doc: "clouds per training shape, drawn from in turn"}
  mlp: {type: int_list, default: "64,128,1024", doc: "widths of the shared per-point MLP (the last is the global feature of FPD)"}
  fc: {type: int_list, default: "512,256", doc: "widths of the classifier head"}
  lr: {type: float, default: 0.001, min: 0, max: 1, doc: Adam learning rate}
  batch_size: {type: int, default: 8, min: 1, max: 65536, doc: "shapes per optimisation step (the global batch with --ranks)"}
  ema_rate: {type: float, default: 0.99, min: 0, max: 1, doc: "rate of the exponential moving average of the weights that is saved"}
  ema_warmup: {type: bool, default: false, doc: "EMA rate min(ema_rate, (1 + s) / (10 + s)) at step s, so the saved average forgets the initialisation"}
  lr_warmup: {type: int, default: 0, min: 0, max: 100000000, doc: "steps of linear learning-rate warm-up from 0"}
  lr_schedule: {type: string, default: constant, choices: [constant, cosine, linear], doc: "the learning rate after the warm-up: constant, a half cosine to 0 at the last step, or linear to 0"}
  grad_clip: {type: float, default: 0, min: 0, doc: "clip the gradient norm to this (0: off)"}
  steps: {type: int, default: 400, min: 1, max: 100000000, doc: "optimisation steps"}
  checkpoint_every: {type: int, default: 100, min: 1, doc: "steps between checkpoints (one is also written on SIGINT/SIGTERM)"}
  seed: {type: int, default: 0, min: 0, doc: "seed of every random draw (same seed and inputs: same bytes)"}
