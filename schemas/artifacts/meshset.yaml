# meshset — a set of triangle meshes in the canonical frame (docs/conventions.md).
kind: meshset
form: folder
required: [index.tsv]
files:
  index.tsv: >-
    tab-separated, header line; columns id, domain, file, vertices, faces,
    source (docs/conventions.md §2), then split (train | test | -) and counterpart (the id
    of the same shape with its domain feature changed, or -)
  meshes/<id>.ply: binary little-endian PLY, float x y z, uchar-int triangle lists
  params.tsv: (synth) the generating parameters of each shape
  rejects.tsv: (import, watertight) id, file, reason for every shape left out
