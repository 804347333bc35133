#!/usr/bin/env bash
# Data from outside the store: sources hashed by content or by stat, through
# ${env.NAME}; a changed file changes the key of what reads it.
. "$(dirname "$0")/lib.sh"
mkdir -p "$T/shapes"
cp "$ROOT/tests/data/meshes/good/cube_quads.obj" "$T/shapes/a.obj"
cp "$ROOT/tests/data/meshes/good/cube.off" "$T/shapes/b.off"
cat >"$T/src.yaml" <<'YAML'
pipeline: src
sources:
  shapes: {path: "${env.TS_TEST_SHAPES}", hash: content}
  quick: {path: "${env.TS_TEST_SHAPES}", hash: stat}
steps:
  imported: {stage: import, in: {meshes: sources.shapes}, params: {domain: cubes}}
  imported_stat: {stage: import, in: {meshes: sources.quick}, params: {domain: cubes}}
  count: {stage: tcount, in: {meshes: imported.meshes}}
YAML
export TS_TEST_SHAPES=$T/shapes
"$TS" check "$T/src.yaml" >"$T/check"
check "check resolves sources through the environment" contains "$T/check" "source shapes         $T/shapes (folder, content"
"$TS" run "$T/src.yaml" >/dev/null 2>"$T/err"
check "a pipeline importing a source runs" test $? = 0
check "the imported meshset counts two shapes" test "$(cat "$TRISHIFT_STORE/store/$(key count "$T/src.yaml")/summary")" = 2
k1=$(key imported "$T/src.yaml")
ks1=$(key imported_stat "$T/src.yaml")
touch -d '2001-01-01' "$T/shapes/a.obj"
check "touching a file changes a stat-hashed source's key" test "$(key imported_stat "$T/src.yaml")" != "$ks1"
check "... but not a content-hashed one's" test "$(key imported "$T/src.yaml")" = "$k1"
echo "# changed" >>"$T/shapes/a.obj"
check "changing a file's content changes the key" test "$(key imported "$T/src.yaml")" != "$k1"
"$TS" status "$T/src.yaml" >"$T/status"
check "status names the changed source" contains "$T/status" "input meshes changed (sources.shapes)"
"$TS" lineage "$TRISHIFT_STORE/store/$k1/meshes" >"$T/lineage"
check "lineage ends at the source folder" contains "$T/lineage" "sources.shapes: $T/shapes"
unset TS_TEST_SHAPES
"$TS" check "$T/src.yaml" 2>"$T/err"
check "an unset variable in a source path: exit 2" test $? = 2
check "... naming it and its position" contains "$T/err" "src.yaml:3:18: environment variable TS_TEST_SHAPES is not set"
