stage: evaluate
version: 1
summary: >-
  Scores one translation method (or a baseline) the way the paper's tables
  do, every shape in the canonical frame as `points` area-weighted surface
  points (each mesh's seeded evaluation cloud). Per source shape: one-sided
  CD input -> output (Table 1), two-sided CD, MMD-CD to the nearest target
  training shape (Table 2's direction), paired CD to the source's synthetic
  counterpart, the judge's p(target). Over the set: MMD, COV and 1-NNA
  against the target test shapes (PointFlow), FPD of the judge's global
  features against the target training shapes (supplement Table 1), the
  success rate and valid_success (judged target, the largest component at
  least 90% of the volume, 0.5-2x the source's volume), components per mesh.
  Mode generation scores a diffusion model's unconditional samples alone:
  MMD-CD, MMD/COV/1-NNA against the target train and test shapes,
  components, wholeness and volume against the training shapes'. Every mean with a bootstrap interval and the number of
  shapes it rests on. Baselines: identity (output = input) and retrieval
  (the nearest target training shape); reconstruction and SDEdit are
  other inputs scored the same way.
resumable: false
inputs:
  sources: {kind: meshset, optional: true, doc: "the source shapes (those of source_split and source_domain are scored); not in mode generation"}
  outputs: {kind: meshset, optional: true, doc: "the translated meshes; each row's source column (or id) names its source shape"}
  target: {kind: meshset, doc: "the target domain's shapes: the train split for MMD-CD, FPD and retrieval, the test split for MMD/COV/1-NNA"}
  counterparts: {kind: meshset, optional: true, doc: "the ideal translations synth knows, by the id in the sources' counterpart column"}
  judge: {kind: judge, optional: true, doc: "the PointNet judge (trishift-pointnet): FPD and success rate"}
outputs:
  evaluation: {kind: evaluation}
params:
  method: {type: string, default: "", doc: "the row label in reports (default: the baseline's name, or 'outputs')"}
  sweep: {type: string, default: "", doc: "the name of a swept setting this row belongs to (e.g. N); report plots the metrics against it"}
  sweep_value: {type: float, default: 0, doc: "the swept setting's value for this row"}
  baseline: {type: string, default: none, choices: [none, identity, retrieval, training], doc: "score a baseline instead of the outputs input: identity and retrieval translate (mode translation), training takes the target's training shapes as samples (mode generation: what a model that gives back its training set scores)"}
  source_split: {type: string, default: test, doc: "which source shapes are translated and scored (all: every one)"}
  source_domain: {type: string, default: "", doc: "only sources of this domain (empty: every one)"}
  target_domain: {type: string, default: "", doc: "the target domain (empty: the domain of the target meshset's first train row); never the source domain"}
  mode: {type: string, default: translation, choices: [translation, generation], doc: "translation: outputs paired with their sources; generation: the outputs are a model's unconditional samples, scored against the target train and test shapes"}
  points: {type: int, default: 2048, min: 16, max: 1000000, doc: "surface points per mesh (paper: 2048)"}
  bootstrap: {type: int, default: 1000, min: 0, max: 1000000, doc: "bootstrap resamples per interval (0: none)"}
  level: {type: float, default: 0.95, min: 0.5, max: 0.999, doc: "the intervals' confidence level"}
  seed: {type: int, default: 0, min: 0, doc: "the evaluation clouds' seed (the same for every method, so they compare on the same points)"}
