stage: import
version: 1
summary: >-
  Meshes from a folder (OBJ, OFF, PLY, STL; flat, ShapeNetCore v1
  <synset>/<model>/model.obj or v2 <synset>/<model>/models/model_normalized.obj)
  into a meshset in the canonical frame (centred, longest side 1, +Y up).
  Optional split lists (one model id per line, files named <domain>_<split>.txt
  or <domain>.txt) choose the shapes and give their domain and split.
  Unreadable shapes go to rejects.tsv with the reason; the rest are kept.
resumable: true
inputs:
  meshes: {kind: folder, doc: the folder to import}
  splits: {kind: folder, optional: true, doc: "split lists: <domain>_<train|test|val>.txt or <domain>.txt"}
  orientations: {kind: folder, optional: true, doc: "orientations.tsv (columns id, up, front; - keeps the step's): the shapes whose up or front differs from the params'"}
outputs:
  meshes: {kind: meshset, doc: the imported shapes, and rejects.tsv}
params:
  layout:
    type: string
    default: auto
    choices: [auto, flat, shapenet_v1, shapenet_v2]
    doc: "auto: ShapeNet v2 if models/model_normalized.obj files exist, v1 if model.obj, else flat"
  synset: {type: string, default: "", doc: "ShapeNet synset folder to import (e.g. 03001627); empty: all"}
  domain: {type: string, default: "", doc: "domain of every shape without a split list; empty: the synset or folder name"}
  up:
    type: string
    default: y
    choices: [y, z, x, -y, -z, -x]
    doc: the axis that points up in the data; it becomes +Y
  front:
    type: string
    default: auto
    choices: [auto, +z, -z, +x, -x]
    doc: "the axis the data's front faces (after up is +Y); a turn about Y makes it +Z. auto: -z for shapenet_v2 (ShapeNetCore v2 faces -Z), +z (unchanged) otherwise"
  weld: {type: float, default: 0, min: 0, max: 0.01, doc: "merge vertices closer than this (0: identical positions only), before normalising"}
  max_rejects: {type: int, default: -1, min: -1, doc: "fail (exit 2) when more shapes than this are rejected; -1: no limit"}
