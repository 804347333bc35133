stage: report
version: 1
summary: >-
  The paper's tables from evaluate steps: Table 1 (one-sided CD input ->
  output) and Table 2 (MMD-CD) with one row per method and one column per
  direction, the FPD and success-rate tables, and one full table per
  direction (every metric, each with its bootstrap interval and n). Every
  cell names the cache key of the evaluate step that made it and, where the
  store's provenance database knows it, the step's name. Written as
  Markdown, CSV and one self-contained HTML page with the grid images
  (relative links, opens offline).
resumable: false
input_steps: true
inputs:
  evaluations: {kind: evaluation, list: true, doc: "evaluate outputs, in the order their rows appear"}
  images: {kind: images, list: true, optional: true, doc: "render outputs whose grids go into the HTML page"}
  models: {kind: model, list: true, optional: true, doc: "diffusion models whose denoising curve (denoise.png) and loss curve go into the page"}
outputs:
  report: {kind: report}
params:
  title: {type: string, default: "trishift report", doc: the page's title}
