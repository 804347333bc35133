stage: translate
version: 2
summary: >-
  Unpaired translation by guided diffusion (paper §4.2-§4.3): each source
  shape's normalized planes f_0 are noised for N forward steps (one Markov
  chain, or one noise draw as EGSDE does), then denoised for N reverse steps
  by the target domain's diffusion model, every reverse step steered by
  eq. 12: y_t <- y_t - eta_cls grad L_cls(y_t, t) - eta_str grad
  ||F(y_t) - F(f_t)||^2, the structure term only while t > S, F a fixed
  low-pass filter (down by filter_factor, then up). The result goes back
  through the normalization's inverse into triplanes with the decoder, ready
  for extract. no_cls and no_spg switch a guidance off (both: SDEdit).
  Shapes run in batches; SIGTERM keeps the finished batches and --resume
  skips them.
resumable: true
thread_dependent: true
inputs:
  planes: {kind: planes, doc: "the source shapes' normalized planes (same statistics and decoder as the model's training planes)"}
  model: {kind: model, doc: "the target domain's diffusion model (train)"}
  classifier: {kind: classifier, optional: true, doc: "the guiding domain classifier (classify); needed unless no_cls or eta_cls 0"}
  judge: {kind: classifier, optional: true, doc: "a separate classifier that picks N per shape when N is auto (never the guiding one)"}
  previous: {kind: triplanes, optional: true, doc: "a retry: an earlier translation of the same shapes (this stage's output); the results the verdicts call valid are kept as they are, the rest translated again with fresh noise at this run's N"}
  verdicts: {kind: evaluation, optional: true, doc: "a retry: the evaluation of previous's meshes (evaluate's per_shape.tsv, its valid column), judged by a judge the final evaluation does not use"}
outputs:
  triplanes: {kind: triplanes}
params:
  source_domain: {type: string, default: "", doc: "the domain to translate from (empty: the one domain of the planes that is not the target)"}
  target_domain: {type: string, default: "", doc: "the classifier's target label (empty: the model's domain)"}
  split: {type: string, default: test, doc: "the split of the source shapes (all: every shape)"}
  N: {type: string, default: "500", doc: "forward steps (an integer from 0 to T), or auto: the smallest N of auto_grid the judge accepts"}
  S: {type: int, default: 250, min: 0, max: 100000, doc: "the structure term acts while t > S (S >= N: never)"}
  eta_str: {type: float, default: 1, min: 0, max: 1000, doc: "weight of the structure term's gradient"}
  eta_cls: {type: float, default: 0.2, min: 0, max: 1000, doc: "weight of the classifier term's gradient"}
  filter_factor: {type: int, default: 4, min: 1, max: 1024, doc: "the low-pass filter averages k x k blocks (divides R)"}
  cls_input: {type: string, default: noisy, choices: [noisy, x0], doc: "what the classifier term reads: y_t at t (noisy, the paper's) or the model's estimate of y_0 from y_t at t 0 (x0), its gradient taken back to y_t with the model's output held (1 / sqrt(abar_t))"}
  mirror_average: {type: bool, default: false, doc: "average the model's prediction at each step with its prediction on the left-right mirrored planes, mapped back (an exactly symmetric denoiser; one forward of twice the batch per step)"}
  estimate_input: {type: string, default: previous, choices: [previous, zero], doc: "a self-conditioned model (train self_condition): its estimate input is the x0 estimate of the step before (previous, as its samples run) or zeros at every step (zero, as half its training items; the translation then reads the source alone, not the model's last guess)"}
  filter: {type: string, default: box, choices: [box, bilinear], doc: "how the block averages go back up: repeated (box) or bilinear"}
  reduction: {type: string, default: sum, choices: [sum, mean], doc: "the structure loss summed over a triplane's values or their mean; the cross-entropy is per shape either way"}
  guidance_form: {type: string, default: paper, choices: [paper, variance, ilvr], doc: "paper: y_t minus the weighted gradients; variance: guided-diffusion's condition_mean (the mean moved by variance * eta * grad log p); ilvr: the structure term as ILVR's projection (after each step while t >= S the low band of y_{t-1} is replaced by the source's noised to t-1; eta_str unused), the classifier's as paper"}
  reference: {type: string, default: chain, choices: [chain, same_noise], doc: "f_t from one Markov chain (paper) or from one noise draw (EGSDE)"}
  sampler: {type: string, default: ddpm, choices: [ddpm, ddim], doc: "ddpm: ancestral steps over [0, N); ddim: `steps` deterministic steps (eta ddim_eta)"}
  steps: {type: int, default: 50, min: 1, max: 100000, doc: "DDIM: timesteps over [0, N)"}
  ddim_eta: {type: float, default: 0, min: 0, max: 1, doc: "DDIM noise: 0 deterministic, 1 as DDPM"}
  variance: {type: string, default: small, choices: [small, large], doc: "DDPM: posterior variance (small) or beta (large)"}
  samples_per_input: {type: int, default: 1, min: 1, max: 1000, doc: "translations per source shape, each with its own noise"}
  batch_size: {type: int, default: 4, min: 1, max: 4096, doc: "shapes per UNet forward"}
  method: {type: string, default: full, choices: [full, no_cls, no_spg, sdedit, cfg], doc: "the ablation as one name (a step matrix can range over it): no_cls or no_spg switches that guidance off, sdedit both; full leaves no_cls and no_spg to decide; cfg: classifier-free guidance by a class-conditional model (train's condition_on) instead of the classifier, the structure term as full"}
  cfg_scale: {type: float, default: 2, min: 0, max: 100, doc: "method cfg: the prediction is the null label's plus cfg_scale times (the target label's minus the null label's): 1 the conditional model alone, 0 the unconditional one"}
  no_cls: {type: bool, default: false, doc: "switch the classifier guidance off"}
  no_spg: {type: bool, default: false, doc: "switch the structure guidance off"}
  trajectory: {type: string, default: "", doc: "comma-separated paper timesteps t whose y_t are also written (trajectory.h5; empty: none)"}
  auto_grid: {type: int_list, default: "150,200,300,400,500", doc: "N: auto tries these, smallest first"}
  auto_confidence: {type: float, default: 0.9, min: 0, max: 1, doc: "N: auto accepts the first N whose result the judge gives this target probability"}
  auto_s_fraction: {type: float, default: 0.5, min: 0, max: 1, doc: "N: auto uses S = this fraction of N (the paper's N sweep: 0.5)"}
  seed: {type: int, default: 0, min: 0, doc: "seed of every random draw (same seed and inputs: same bytes)"}
