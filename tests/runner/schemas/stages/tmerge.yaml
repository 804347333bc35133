# A test stage with a list input: the texts of its parts, one per line, in order.
stage: tmerge
version: 1
summary: joins text artifacts in the order given (runner tests only)
inputs:
  parts: {kind: text, list: true}
  extra: {kind: text, optional: true}
outputs:
  summary: {kind: text}
params:
  sep: {type: string, default: "-"}
