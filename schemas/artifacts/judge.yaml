# judge — the PointNet domain classifier that scores translations (trishift-pointnet).
kind: judge
form: folder
required: [judge.h5]
files:
  judge.h5: "/weights/<name>, /ema/<name>; attribute config (YAML): kind judge, domains (label order), mlp, fc, points"
  loss.tsv: the training loss of every step
  loss.png: the loss curve
  accuracy.tsv: per domain and overall, the held-out accuracy (EMA weights)
  confusion.tsv: rows true domain, columns predicted domain, counts
