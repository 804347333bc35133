stage: render
version: 1
summary: >-
  Pictures of meshsets through OpenGL off screen (EGL, no display): one
  thumbnail per mesh from a fixed three-quarter camera with soft shading on
  white (the paper's Fig. 7 style), and grid images with one row per source
  shape and one column per meshset (e.g. input | translation | SDEdit |
  counterpart). Rows are the first meshset's shapes (of split/domain); a
  later meshset's mesh joins a row when its id, source or counterpart names
  the row's id.
resumable: false
inputs:
  meshes: {kind: meshset, list: true, doc: "the grid's columns, in order ([sources.meshes, translated.meshes, ...])"}
outputs:
  images: {kind: images}
params:
  columns: {type: string, default: "", doc: "comma-separated column titles (default: column 1, 2, ...)"}
  split: {type: string, default: test, doc: "rows: the first meshset's shapes of this split (all: every one)"}
  domain: {type: string, default: "", doc: "rows: only shapes of this domain (empty: every one)"}
  max_rows: {type: int, default: 8, min: 1, max: 10000, doc: "rows per grid image (more rows: grid-2.png, ...)"}
  size: {type: int, default: 256, min: 32, max: 4096, doc: "thumbnail width and height in pixels"}
  azimuth: {type: float, default: 35, min: -360, max: 360, doc: "camera azimuth in degrees about +Y from the front (+Z)"}
  elevation: {type: float, default: 22, min: -89, max: 89, doc: "camera elevation in degrees"}
