# samples — occupancy samples per shape (docs/conventions.md §2).
kind: samples
form: folder
required: [index.tsv]
files:
  index.tsv: "id, domain, split, file, points, uniform (the first `uniform` points are the uniform ones), inside_fraction, counterpart, volume_fraction, occupancy_z, decided_by"
  <id>.vdb: >-
    OpenVDB file with FloatGrid "sdf" (level set of the watertight mesh,
    class level set) and PointDataGrid "points" with float attribute "occ"
    (1 inside, 0 outside, decided exactly against the mesh); file metadata
    id, domain, split, uniform, near_surface, sigma
  rejects.tsv: id, file, reason
