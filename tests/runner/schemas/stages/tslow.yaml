# A test stage that takes its time and can resume (runner tests only).
stage: tslow
version: 1
summary: counts to `steps`, one step per 50 ms, resumable
resumable: true
shards: items
thread_dependent: true
inputs:
  upstream: {kind: text, optional: true}
outputs:
  out: {kind: text}
params:
  steps: {type: int, default: 10, min: 1, max: 100000}
  label: {type: string, default: x}
