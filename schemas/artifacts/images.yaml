# images — rendered pictures of meshsets (trishift-render).
kind: images
form: folder
required: [index.tsv]
files:
  index.tsv: "row, column, title, id, file: every thumbnail and where it sits in the grids"
  grid.png: "the first grid (grid-2.png, ... when there are more rows than max_rows)"
  thumbs/<column>/<id>.png: one thumbnail per mesh
