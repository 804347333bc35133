# A test stage: counts the rows of a meshset, times mult.
stage: tcount
version: 1
summary: counts the shapes of a meshset (runner tests only)
inputs:
  meshes: {kind: meshset}
outputs:
  summary: {kind: text}
params:
  mult: {type: int, default: 1, min: 1, max: 1000}
  note: {type: string, default: ""}
