stage: normalize
version: 1
summary: >-
  Per-channel statistics over the training planes (mean and standard
  deviation over every plane and position), bounds mean +- k std, each
  channel scaled so the bounds become -1 and 1. Values beyond +-threshold
  after scaling are clamped to +-threshold (or replaced by the median or a
  Gaussian-weighted mean of their 3x3 neighbourhood). The statistics are
  stored to invert the scaling, and a `stats` input reuses another set's
  statistics (the other domain, test shapes) instead of computing them.
resumable: false
inputs:
  triplanes: {kind: triplanes}
  stats: {kind: planes, optional: true, doc: "reuse this set's statistics"}
outputs:
  planes: {kind: planes}
params:
  k: {type: float, default: 3, min: 0.1, max: 1000, doc: "bounds at mean +- k std (NFD: 16)"}
  smooth: {type: string, default: clamp, choices: [clamp, median, gaussian, none], doc: "what replaces an extreme value: +-threshold (clamp), its 3x3 median or Gaussian-weighted mean (these delete thin parts), or nothing (none: values may lie beyond +-1)"}
  threshold: {type: float, default: 1, min: 0.01, max: 1000, doc: "a scaled value beyond +-threshold is extreme"}
  split: {type: string, default: train, doc: "the split whose planes give the statistics (all: every shape)"}
