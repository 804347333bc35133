stage: fit
version: 2
summary: >-
  Triplanes per shape from occupancy samples, with one occupancy decoder for
  every domain they serve. Stage A fits the decoder and the triplanes of a
  subset drawn from all input domains jointly; stage B fits every other
  shape's triplane to the frozen decoder, shapes in parallel. With a decoder
  input, only stage B runs. Each step draws a fresh batch of points per shape
  from its samples, leaving out a held-out part of the uniform points, on
  which the fit is scored (IoU).
resumable: true
thread_dependent: true
shards: head
inputs:
  samples: {kind: samples, list: true, doc: "occupancy samples, one set per domain ([a.samples, b.samples])"}
  decoder: {kind: triplanes, optional: true, doc: "fit to this set's decoder (stage B only), e.g. test shapes or another domain"}
outputs:
  triplanes: {kind: triplanes}
params:
  resolution: {type: int, default: 32, min: 4, max: 1024, doc: "R (paper: 128)"}
  channels: {type: int, default: 4, min: 1, max: 256, doc: "C (paper: 32)"}
  fourier_features: {type: int, default: 32, min: 1, max: 1024, doc: "M: the Fourier layer gives 2M features"}
  hidden: {type: int, default: 128, min: 8, max: 4096, doc: width of the three hidden layers}
  subset: {type: int, default: 16, min: 1, max: 100000, doc: "shapes fitted with the decoder in stage A (paper: 200)"}
  steps_a: {type: int, default: 1500, min: 0, max: 10000000, doc: optimisation steps of stage A}
  steps_b: {type: int, default: 600, min: 0, max: 10000000, doc: optimisation steps per shape in stage B}
  points_per_step: {type: int, default: 2048, min: 16, max: 10000000, doc: points drawn per shape and step}
  lr: {type: float, default: 0.001, min: 0, max: 1, doc: Adam learning rate of the decoder}
  lr_planes: {type: float, default: 0.01, min: 0, max: 10, doc: Adam learning rate of the triplanes}
  loss: {type: string, default: l2, choices: [l2, bce], doc: "l2 on occupancy (paper eq. 7) or BCE on logits (NFD)"}
  tv: {type: float, default: 1.0, min: 0, max: 1000, doc: "weight of the total-variation regulariser on the planes (0: off)"}
  l2_planes: {type: float, default: 0, min: 0, max: 1000, doc: "weight of the L2 regulariser on the planes (0: off)"}
  lr_schedule: {type: string, default: constant, choices: [constant, cosine], doc: "constant rates, or each stage's rates along a half cosine to 0 at its last step (annealing the optimiser's noise out of the planes)"}
  init_std: {type: float, default: 0.1, min: 0, max: 10, doc: "standard deviation of the planes' random initialisation (0: zeros)"}
  feature_noise: {type: float, default: 0, min: 0, max: 10, doc: "Gaussian noise of this standard deviation added to the planes' features before every decoding in fitting (0: none)"}
  holdout: {type: float, default: 0.1, min: 0, max: 0.9, doc: fraction of the uniform points kept out of fitting and used for IoU}
  checkpoint_every: {type: int, default: 100, min: 1, doc: stage A steps between checkpoints}
  seed: {type: int, default: 0, min: 0, doc: "seed of every random draw (same seed and inputs: same bytes)"}
  max_rejects: {type: int, default: -1, min: -1, doc: "fail (exit 2) when more shapes than this are rejected; -1: no limit"}
