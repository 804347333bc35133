# expect: 2:1 the pipeline is missing the required key 'steps'
pipeline: t
