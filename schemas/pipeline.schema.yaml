# The shape of a pipeline file, checked by `trishift check` before anything
# else. The checker understands: type (map, list, string, scalar), properties
# (the allowed keys, each with its own schema), required, values (schema for
# every value of a map whose keys are names), names (a map's keys must be
# identifiers), enum, min_items, doc.
version: 1
type: map
required: [pipeline, steps]
properties:
  pipeline:
    type: string
    names: true
    doc: the pipeline's name (letters, digits, '_' and '-')
  description: {type: string}
  vars:
    type: map
    names: true
    values: {type: scalar}
    doc: values that ${name} refers to in params, inputs and source paths
  lists:
    type: map
    names: true
    values: {type: list}
    doc: "named value lists that several matrices share (matrix: {dir: NAME})"
  sources:
    type: map
    names: true
    doc: data from outside the store, hashed like any artifact
    values:
      type: map
      required: [path]
      properties:
        path: {type: string, doc: "a folder or file; ${env.NAME} reads the environment"}
        hash: {type: string, enum: [content, stat], doc: "content: sha256 of every file; stat: path, size, mtime"}
        kind: {type: string, doc: "artifact kind (default: folder or file)"}
        doc: {type: string}
  steps:
    type: map
    names: true
    min_items: 1
    values:
      type: map
      required: [stage]
      properties:
        stage: {type: string, doc: "a stage with a schema in schemas/stages/"}
        in:
          type: map
          names: true
          values: {type: any, doc: "STEP.OUTPUT or sources.NAME; a list of them for a list input (STEP@*.OUTPUT: every instance of a matrix)"}
        params:
          type: map
          names: true
          values: {type: any}
        resources:
          type: map
          doc: "what a cluster executor asks for this step (the stage schema's hints otherwise)"
          properties:
            cpus: {type: scalar, doc: "cpus per task (default: the runner's --threads)"}
            mem: {type: scalar, doc: "memory, 16G or 512M"}
            time: {type: scalar, doc: "time limit: 2h, 90m, 1d or Slurm's HH:MM:SS"}
            gpus: {type: scalar}
            ranks: {type: scalar, doc: "data-parallel processes of train, classify, pointnet (--ranks)"}
        shards:
          type: scalar
          doc: "split the step into N jobs (STEP#0..STEP#N-1, after STEP#head where the stage has a head job) and a merge named STEP whose output and key equal the unsharded step's (stages whose schema says shards:)"
        matrix:
          type: map
          names: true
          values: {type: any}
          doc: "one step per combination of the lists' values, named STEP@v1-v2; ${matrix.KEY} is the instance's value; an item may be a mapping (its fields are ${matrix.KEY.FIELD}, its name field or joined fields name the instance)"
        doc: {type: string}
