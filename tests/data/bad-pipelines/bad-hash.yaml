# expect: 4:28 sources.data.hash: 'md5' is not one of: content, stat
pipeline: t
sources:
  data: {path: /tmp, hash: md5}
steps:
  a: {stage: synth}
