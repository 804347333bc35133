stage: sample
version: 1
summary: >-
  Occupancy samples per watertight shape into one .vdb each: the level set
  "sdf" and a point grid "points" with attribute "occ". Points are uniform in
  the triplane cube [-0.55, 0.55]^3 plus near-surface points (area-weighted
  surface points with Gaussian noise). Occupancy is exact: decided against the
  mesh by ray parity over a BVH; the level set only answers for points more
  than two voxels from the surface.
resumable: true
shards: items
inputs:
  meshes: {kind: meshset, doc: watertight shapes}
outputs:
  samples: {kind: samples}
params:
  uniform: {type: int, default: 100000, min: 0, max: 100000000, doc: "points uniform in the cube (paper: 250000)"}
  near_surface: {type: int, default: 100000, min: 0, max: 100000000, doc: "points near the surface (paper: 250000)"}
  sigma: {type: float, default: 0.01, min: 0, max: 0.5, doc: standard deviation of the near-surface noise}
  sigma2: {type: float, default: 0, min: 0, max: 0.5, doc: "a second, wider noise for half the near-surface points (0: off)"}
  voxel: {type: float, default: 0.0078125, min: 0.001, max: 0.1, doc: "voxel of the level set (default 1/128)"}
  seed: {type: int, default: 0, min: 0, doc: "seed of every random draw (same seed and inputs: same bytes)"}
  max_rejects: {type: int, default: -1, min: -1, doc: "fail (exit 2) when more shapes than this are rejected; -1: no limit"}
