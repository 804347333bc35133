# classifier — a time-dependent domain classifier on noisy planes (docs/conventions.md §2 model layout).
kind: classifier
form: folder
required: [classifier.h5]
files:
  classifier.h5: >-
    /weights/<name> and /ema/<name> with guided-diffusion's EncoderUNetModel
    state_dict names (attention pool "out.2"), root attribute config (YAML:
    kind classifier, plane_mode, C, R, T, the model flags, domains in label
    order, planes_fingerprint)
  loss.tsv: step, loss (the training cross-entropy of every step)
  loss.png: the loss curve
  accuracy.tsv: "bucket, t_lo, t_hi, shapes, draws, accuracy: held-out accuracy per timestep bucket (EMA weights)"
  accuracy.png: held-out accuracy against t
