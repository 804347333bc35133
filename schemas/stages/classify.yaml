stage: classify
version: 1
summary: >-
  The time-dependent domain classifier of paper §4.3: guided-diffusion's
  EncoderUNet with attention pooling (plane_mode crossplane or concat, as
  train) on the normalized planes of two or more domains. Each step draws t
  uniformly in [0, t_max] per shape and trains on x_t ~ q(x_t | x_0) with
  cross-entropy; AdamW, EMA, gradient clipping, checkpoints every
  checkpoint_every steps and on SIGINT/SIGTERM through the same training
  loop as train, so a resumed run ends with the uninterrupted run's bytes.
  Held-out accuracy (the eval_split, EMA weights) per timestep bucket
  (t < 100, 100-250, 250-500, 500-750, >= 750) goes to accuracy.tsv,
  accuracy.png and the metrics.
resumable: true
thread_dependent: true
ranks: true
inputs:
  planes: {kind: planes, doc: "normalized triplanes of every domain to tell apart"}
  extra: {kind: planes, optional: true, doc: "more training shapes (their split's), normalized with the planes' statistics and fitted to their decoder; the held-out accuracy stays on the planes' own eval_split"}
outputs:
  classifier: {kind: classifier}
params:
  domains: {type: string, default: "", doc: "comma-separated domains in label order (empty: every domain of the planes, in order of first appearance)"}
  split: {type: string, default: train, doc: "the split to train on (all: every shape)"}
  eval_split: {type: string, default: test, doc: "the split of the held-out accuracy (the training split when it has no shape)"}
  diffusion_steps: {type: int, default: 1000, min: 2, max: 100000, doc: "T of the diffusion model it will guide"}
  t_max: {type: int, default: -1, min: -1, max: 100000, doc: "largest t drawn in training (-1: T - 1)"}
  plane_mode: {type: string, default: crossplane, choices: [crossplane, concat], doc: "crossplane: the paper's cross-plane convolutions; concat: the three planes stacked as channels (Table 3 ablation)"}
  model_channels: {type: int, default: 32, min: 32, max: 4096, doc: "UNet base width (guided-diffusion num_channels; paper: 128)"}
  channel_mult: {type: int_list, default: "1,2", doc: "width multiplier per resolution level, comma-separated (guided-diffusion channel_mult)"}
  num_res_blocks: {type: int, default: 1, min: 1, max: 16, doc: "residual blocks per level"}
  attention_resolutions: {type: int_list, default: "8", doc: "resolutions (R / downsampling) with attention"}
  num_head_channels: {type: int, default: 32, min: 1, doc: "channels per attention head (the pool's too)"}
  dropout: {type: float, default: 0, min: 0, max: 0.9, doc: "dropout in the residual blocks"}
  use_scale_shift_norm: {type: bool, default: true, doc: "FiLM-style timestep conditioning (guided-diffusion use_scale_shift_norm)"}
  resblock_updown: {type: bool, default: true, doc: "guided-diffusion's classifier default"}
  mirror: {type: bool, default: false, doc: "augment with the exact left-right mirror of each triplane (x -> -x), drawn with probability 1/2 per item"}
  lr: {type: float, default: 0.0003, min: 0, max: 1, doc: "AdamW learning rate (guided-diffusion's classifier: 3e-4)"}
  weight_decay: {type: float, default: 0.05, min: 0, max: 10, doc: "AdamW decoupled weight decay"}
  batch_size: {type: int, default: 16, min: 1, max: 65536, doc: "shapes per optimisation step (the global batch with --ranks)"}
  ema_rate: {type: float, default: 0.999, min: 0, max: 1, doc: "rate of the exponential moving average of the weights that is saved"}
  ema_warmup: {type: bool, default: true, doc: "EMA rate min(ema_rate, (1 + s) / (10 + s)) at step s, so the saved average forgets the initialisation"}
  lr_warmup: {type: int, default: 0, min: 0, max: 100000000, doc: "steps of linear learning-rate warm-up from 0"}
  lr_schedule: {type: string, default: constant, choices: [constant, cosine, linear], doc: "the learning rate after the warm-up: constant, a half cosine to 0 at the last step, or linear to 0"}
  grad_clip: {type: float, default: 1, min: 0, doc: "clip the gradient norm to this (0: off)"}
  steps: {type: int, default: 2000, min: 1, max: 100000000, doc: "optimisation steps"}
  checkpoint_every: {type: int, default: 200, min: 1, doc: "steps between checkpoints (one is also written on SIGINT/SIGTERM)"}
  eval_draws: {type: int, default: 8, min: 1, max: 10000, doc: "noisy draws per held-out shape and bucket"}
  seed: {type: int, default: 0, min: 0, doc: "seed of every random draw (same seed and inputs: same bytes)"}
