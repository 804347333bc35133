# model — a trained diffusion model (docs/conventions.md §2).
kind: model
form: folder
required: [model.h5]
files:
  model.h5: >-
    /weights/<name> and /ema/<name> with guided-diffusion's state_dict names,
    root attribute config (YAML: the model flags, plane_mode, T, the beta
    schedule, C, R, domain, steps)
  loss.tsv: step, loss (the training MSE of every step)
  loss.png: the loss curve (log scale; raw and running mean)
  samples.h5: (samples > 0) EMA samples from pure noise in the planes layout (normalized, with /stats and /decoder)
