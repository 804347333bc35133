stage: extract
version: 1
summary: >-
  Triplanes and their decoder to meshes: occupancy decoded coarse-to-fine
  (every point of a res0 grid, then at each doubling only the cells whose
  corners straddle the iso level, dilated by one cell, up to `resolution`;
  mode dense decodes every point to check it), then the sparse marching
  cubes of the geometry kernels over the straddling bricks. Works on any
  triplanes artifact (translate's, fit's), on normalized planes and on a
  diffusion model's unconditional samples (both through the inverse of
  their statistics); each mesh keeps its source id and
  gets its triplane's domain. Reports per shape the decoder evaluations,
  time, faces, components and closedness; min_component drops floating
  blobs below a fraction of the shape's volume. Resumable per shape.
resumable: true
shards: items
inputs:
  triplanes: {kind: triplanes, optional: true, doc: "raw triplanes (fit's, translate's); one of the three inputs"}
  planes: {kind: planes, optional: true, doc: "normalized planes (normalize's): decoded through the inverse of their /stats"}
  model: {kind: model, optional: true, doc: "a diffusion model: its unconditional samples (samples.h5), decoded through the inverse of their /stats"}
outputs:
  meshes: {kind: meshset, doc: "meshes, report.tsv and rejects.tsv"}
params:
  resolution: {type: int, default: 128, min: 8, max: 2048, doc: "cells per side of the finest grid (the paper: 256); res0 times a power of two"}
  res0: {type: int, default: 32, min: 2, max: 2048, doc: "cells per side of the first, fully decoded grid"}
  mode: {type: string, default: hierarchical, choices: [hierarchical, dense], doc: "hierarchical: decode coarse-to-fine near the surface; dense: decode every grid point (the reference)"}
  iso: {type: float, default: -1, min: -1, max: 1000, doc: "the occupancy level of the surface (-1: 0.5 for an l2 decoder, 0 for a bce logit)"}
  min_component: {type: float, default: 0, min: 0, max: 1, doc: "drop connected parts below this fraction of the shape's volume (0: keep all)"}
  split: {type: string, default: all, doc: "the split of the shapes to extract (all: every shape)"}
  batch_points: {type: int, default: 65536, min: 256, max: 100000000, doc: "points per decoder call"}
  max_rejects: {type: int, default: -1, min: -1, doc: "fail (exit 2) when more shapes than this are rejected; -1: no limit"}
