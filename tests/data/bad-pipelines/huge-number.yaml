# expect: 6:21 param count: 123456789012345678901234567890 is out of the 64-bit integer range
pipeline: t
steps:
  a:
    stage: synth
    params: {count: 123456789012345678901234567890}
