stage: watertight
version: 1
summary: >-
  A closed, oriented, 2-manifold mesh per shape through OpenVDB: unsigned
  distance on a narrow band, shifted out by `offset`, every region it encloses
  filled, iso-surface at zero (the role ManifoldPlus plays in the paper).
  Each output is checked (closed, manifold, outward, positive volume, no input
  part lost) and reported with faces in/out, components, genus and the
  one-sided Chamfer distance from the input surface to the output.
resumable: true
shards: items
inputs:
  meshes: {kind: meshset}
outputs:
  meshes: {kind: meshset, doc: "watertight shapes, report.tsv and rejects.tsv"}
params:
  voxel: {type: float, default: 0.00390625, min: 0.0005, max: 0.1, doc: "voxel size in the canonical frame (default 1/256)"}
  offset: {type: float, default: 1.0, min: 0.25, max: 8, doc: "distance of the output surface outside the input, in voxels"}
  adaptivity: {type: float, default: 0, min: 0, max: 1, doc: "OpenVDB adaptive meshing (0: uniform triangles; >0 simplifies)"}
  check_points: {type: int, default: 20000, min: 100, max: 10000000, doc: "input surface samples for the Chamfer and lost-part checks"}
  seed: {type: int, default: 0, min: 0, doc: "seed of every random draw (same seed and inputs: same bytes)"}
  max_rejects: {type: int, default: -1, min: -1, doc: "fail (exit 2) when more shapes than this are rejected; -1: no limit"}
