stage: train
version: 1
summary: >-
  A DDPM (epsilon prediction, MSE, t uniform, linear beta schedule scaled as
  guided-diffusion scales it when T is not 1000) on the normalized planes of
  one domain's train split, with guided-diffusion's UNet in cross-plane or
  concat mode. Adam, EMA, gradient clipping, dropout. Checkpoints (weights,
  EMA, Adam moments, step, RNG state, data order, loss history) every
  checkpoint_every steps and on SIGINT/SIGTERM; a resumed run ends with the
  weights of an uninterrupted one, bit for bit, at the same thread count.
resumable: true
thread_dependent: true
ranks: true
inputs:
  planes: {kind: planes, doc: normalized triplanes}
  extra: {kind: planes, optional: true, doc: "more training shapes (of domain, their split's), normalized with the planes' statistics and fitted to their decoder; the denoising curve stays on the planes' own held-out shapes"}
outputs:
  model: {kind: model}
params:
  domain: {type: string, default: "", doc: "the domain to learn (needed when the planes hold several); with condition_on, the one its denoising curve and samples are of"}
  condition_on: {type: string, default: "", doc: "comma-separated domains: one class-conditional model of all of them (guided-diffusion's label_emb; the label is the domain's place in the list), for classifier-free guidance in translate (method cfg); empty: an unconditional model of domain"}
  label_dropout: {type: float, default: 0.1, min: 0, max: 1, doc: "with condition_on: the probability that a training item's label is the null one (the unconditional model that classifier-free guidance needs)"}
  split: {type: string, default: train, doc: "the split to learn from (all: every shape)"}
  diffusion_steps: {type: int, default: 1000, min: 2, max: 100000, doc: T}
  plane_mode: {type: string, default: crossplane, choices: [crossplane, concat], doc: "crossplane: the paper's cross-plane convolutions; concat: the three planes stacked as channels (Table 3 ablation)"}
  model_channels: {type: int, default: 32, min: 32, max: 4096, doc: "UNet base width (guided-diffusion num_channels; paper: 128)"}
  channel_mult: {type: int_list, default: "1,2", doc: "width multiplier per resolution level, comma-separated (guided-diffusion channel_mult)"}
  num_res_blocks: {type: int, default: 1, min: 1, max: 16, doc: "residual blocks per level"}
  attention_resolutions: {type: int_list, default: "8", doc: "resolutions (R / downsampling) with attention, as guided-diffusion's flag"}
  num_head_channels: {type: int, default: 32, min: 1, doc: "channels per attention head"}
  dropout: {type: float, default: 0, min: 0, max: 0.9, doc: "dropout in the residual blocks"}
  use_scale_shift_norm: {type: bool, default: true, doc: "FiLM-style timestep conditioning (guided-diffusion use_scale_shift_norm)"}
  resblock_updown: {type: bool, default: false, doc: "down- and upsample inside residual blocks instead of by separate layers"}
  prediction: {type: string, default: eps, choices: [eps, x0, v], doc: "what the network predicts: the noise, the clean planes x0, or v = sqrt(abar) eps - sqrt(1 - abar) x0"}
  sigma_data: {type: float, default: 1, min: 0.001, max: 1000, doc: "with prediction v, the data's standard deviation in EDM's preconditioning (Karras et al. 2022): the x0 estimate passes x_t through below that noise level and is predicted above it (1: plain v; the demo's normalized planes have about 0.3)"}
  min_snr_gamma: {type: float, default: 0, min: 0, max: 1000, doc: "Min-SNR-gamma loss weighting (0: uniform weight on the prediction's MSE)"}
  focus_t: {type: int, default: 0, min: 0, max: 100000, doc: "with focus_fraction: t is drawn from [0, focus_t) with that probability, else from [0, T); set it to the translation's N so that the steps a translation runs get the training (0: t uniform in [0, T))"}
  focus_fraction: {type: float, default: 0, min: 0, max: 1, doc: "the probability of a draw from [0, focus_t)"}
  occupancy_loss: {type: float, default: 0, min: 0, max: 1000, doc: "weight of the occupancy term: the planes' frozen decoder decodes the x0 estimate and the clean planes at points of the shape (half uniform, half in the band of its inside cells) and the squared difference of the occupancies (BCE for a bce decoder) joins the loss, so an error counts by what it does to the shape; needs prediction x0 and planes that carry their decoder (0: off)"}
  occupancy_t_max: {type: int, default: 0, min: 0, max: 100000, doc: "the occupancy term acts on the draws with t below this (0: every t)"}
  occupancy_points: {type: int, default: 2048, min: 2, max: 10000000, doc: "points per item of the occupancy term"}
  occupancy_grid: {type: int, default: 48, min: 4, max: 512, doc: "the lattice over [-0.5, 0.5]^3 whose inside cells and their neighbours are the occupancy term's band, found once per training shape"}
  self_condition: {type: bool, default: false, doc: "self-conditioning (Chen et al. 2022): the model also reads its own previous x0 estimate (in training, half of the items a held estimate from a first forward; while sampling, the one made at the step before); one more forward in most training steps"}
  mirror: {type: bool, default: false, doc: "augment with the exact left-right mirror of each triplane (x -> -x), drawn with probability 1/2 per item"}
  lr: {type: float, default: 0.0001, min: 0, max: 1, doc: "Adam learning rate"}
  batch_size: {type: int, default: 16, min: 1, max: 65536, doc: "shapes per optimisation step (the global batch with --ranks)"}
  ema_rate: {type: float, default: 0.999, min: 0, max: 1, doc: "rate of the exponential moving average of the weights that is saved"}
  ema_warmup: {type: bool, default: true, doc: "EMA rate min(ema_rate, (1 + s) / (10 + s)) at step s, so the saved average forgets the initialisation"}
  lr_warmup: {type: int, default: 0, min: 0, max: 100000000, doc: "steps of linear learning-rate warm-up from 0"}
  lr_schedule: {type: string, default: constant, choices: [constant, cosine, linear], doc: "the learning rate after the warm-up: constant, a half cosine to 0 at the last step, or linear to 0"}
  grad_clip: {type: float, default: 1, min: 0, doc: "clip the gradient norm to this (0: off)"}
  steps: {type: int, default: 2000, min: 1, max: 100000000, doc: "optimisation steps"}
  checkpoint_every: {type: int, default: 200, min: 1, doc: "steps between checkpoints (one is also written on SIGINT/SIGTERM)"}
  samples: {type: int, default: 0, min: 0, max: 100000, doc: "EMA samples generated from noise at the end (0: none)"}
  sample_steps: {type: int, default: 0, min: 0, max: 100000, doc: "the samples' sampler: 0 for DDPM ancestral steps over every t, else DDIM over this many spaced steps"}
  sample_eta: {type: float, default: 0, min: 0, max: 1, doc: "the DDIM samples' noise: 0 deterministic, 1 as DDPM's posterior variance at the spaced steps"}
  sample_temperature: {type: float, default: 1, min: 0, max: 4, doc: "the samples' starting noise x_T is this times a standard normal draw: below 1 the samples keep nearer the model's typical shapes"}
  sample_guidance: {type: float, default: 0, min: 0, max: 10, doc: "the samples' autoguidance weight w: the model's output is the EMA's + w (EMA's - the raw trained weights'), at t from sample_guidance_t_min (0: the EMA alone)"}
  sample_guidance_t_min: {type: int, default: 0, min: 0, doc: "the lowest t the samples' autoguidance acts at (below it the EMA alone)"}
  resolution: {type: int, default: 0, min: 0, doc: "expected R (0: take it from the planes)"}
  channels: {type: int, default: 0, min: 0, doc: "expected C (0: take it from the planes)"}
  seed: {type: int, default: 0, min: 0, doc: "seed of every random draw (same seed and inputs: same bytes)"}
