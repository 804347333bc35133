# expect: 4:3 cycle between steps: a -> c -> b -> a
pipeline: t
steps:
  a: {stage: tslow, in: {upstream: c.out}}
  b: {stage: tslow, in: {upstream: a.out}}
  c: {stage: tslow, in: {upstream: b.out}}
