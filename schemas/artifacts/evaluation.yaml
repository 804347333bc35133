# evaluation — one method's scores (trishift-evaluate).
kind: evaluation
form: folder
required: [summary.tsv, per_shape.tsv, metrics.yaml]
files:
  summary.tsv: "metric, value, lo, hi, n, note: every number with its bootstrap interval and the shapes it rests on"
  per_shape.tsv: "per source shape: id, output, cd_input, cd_two_sided, mmd_cd, nearest_train, paired_cd, p_target, judged"
  metrics.yaml: the summary as flat name value pairs, plus method, baseline, source and target domains
