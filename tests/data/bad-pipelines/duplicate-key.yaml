# expect: 6:3 duplicate key 'a' (first at line 4)
pipeline: t
steps:
  a: {stage: synth}
  b: {stage: synth}
  a: {stage: synth}
