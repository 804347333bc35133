stage: synth
version: 1
summary: >-
  Procedural furniture in the canonical frame (centred, longest side 1, +Y up,
  front +Z): chairs with and without armrests, tall and short tables, each a
  union of overlapping closed parts. Each shape records its generating
  parameters and the id of its counterpart (the same shape with the domain
  feature changed).
resumable: true
inputs: {}
outputs:
  meshes:
    kind: meshset
    doc: the shapes, with params.tsv (generating parameters per shape)
  counterparts:
    kind: meshset
    doc: each shape with its domain feature changed (no rows unless counterparts is true)
params:
  kind:
    type: string
    default: armchair
    choices: [armchair, armless_chair, table_tall, table_short, chair, table]
    doc: domain to generate; chair = armchair + armless_chair, table = table_tall + table_short
  count:
    type: int
    default: 16
    min: 1
    max: 100000
    doc: shapes per domain (chair and table make count of each sub-domain)
  seed:
    type: int
    default: 0
    min: 0
    max: 9007199254740991
    doc: shape i of a domain depends only on (seed, domain, i)
  test_fraction:
    type: float
    default: 0.2
    min: 0
    max: 1
    doc: the last round(count * test_fraction) shapes of each domain form the test split
  counterparts:
    type: bool
    default: false
    doc: also write every shape's counterpart to the counterparts output
  segments:
    type: int
    default: 16
    min: 6
    max: 256
    doc: sides of round parts (legs, pedestals, round tops)
