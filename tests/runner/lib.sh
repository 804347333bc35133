# Helpers for the runner's shell tests: a scratch store, the test stages on
# the runner's search path, and check NAME COMMAND... printing PASS/FAIL.
set -u
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
BIN=${BIN:-bin}
case $BIN in /*) ;; *) BIN=$ROOT/$BIN ;; esac
TS=$BIN/trishift
export TRISHIFT_PATH=$ROOT/tests/runner/stages
export TRISHIFT_SCHEMAS=$ROOT/tests/runner/schemas
T=$(mktemp -d /tmp/ts-runner-XXXXXX)
export TRISHIFT_STORE=$T/artifacts
trap '[ -n "${KEEP_T:-}" ] || rm -rf "$T"' EXIT

check() {
    local name=$1
    shift
    if "$@"; then echo "PASS $name"; else echo "FAIL $name: $*"; fi
}

# contains FILE TEXT: the file holds the text (shows the file if not)
contains() {
    if grep -qF -- "$2" "$1"; then return 0; fi
    echo "  --- $1 does not contain: $2"
    sed 's/^/  | /' "$1" | head -40
    return 1
}
lacks() { ! grep -qF -- "$2" "$1"; }

# key STEP [check args...]: the step's full cache key as `check` prints it
key() {
    local step=$1
    shift
    "$TS" check "$@" 2>/dev/null | awk -v s="$step" '$1 == "step" && $2 == s { print $6 }'
}

# status_of RUN STEP: the step's status in run RUN of provenance.db
status_of() {
    sqlite3 "$TRISHIFT_STORE/provenance.db" "SELECT status FROM steps WHERE run_id=$1 AND name='$2' ORDER BY id DESC LIMIT 1"
}
last_run() { sqlite3 "$TRISHIFT_STORE/provenance.db" "SELECT max(id) FROM runs"; }

# A small pipeline used by several tests: synth -> tcount, and a tslow.
write_pipeline() {
    cat >"$1" <<YAML
pipeline: small
vars: {n: 4, seed: 3}
steps:
  chairs:
    stage: synth
    params: {kind: armchair, count: "\${n}", seed: "\${seed}"}
  tables:
    stage: synth
    params: {kind: table_short, count: 3}
  count:
    stage: tcount
    in: {meshes: chairs.meshes}
    params: {mult: 2}
YAML
}

# A small fit over five synth chairs, watertight, sample and fit each split
# into N shares (write_sharded_pipeline FILE N; N empty: unsharded).
write_sharded_pipeline() {
    local sh=""
    [ -n "$2" ] && sh=", shards: $2"
    cat >"$1" <<YAML
pipeline: sharded
steps:
  chairs: {stage: synth, params: {kind: armchair, count: 5, test_fraction: 0}}
  wt: {stage: watertight, in: {meshes: chairs.meshes}, params: {voxel: 0.0078125}$sh}
  samp: {stage: sample, in: {meshes: wt.meshes}, params: {uniform: 8000, near_surface: 8000}$sh}
  fit:
    stage: fit
    in: {samples: [samp.samples]}
    params: {resolution: 16, channels: 4, fourier_features: 8, hidden: 32, points_per_step: 512, subset: 2, steps_a: 60, steps_b: 40}
    ${sh#, }
YAML
}
