#!/usr/bin/env bash
# Cache keys and the store: stable keys, format-independent keys, what a
# param, input or binary change invalidates, all-cached reruns, corrupted
# and deleted outputs rebuilt, status explaining staleness, --force, --only,
# failures, lineage, log and gc.
. "$(dirname "$0")/lib.sh"
P=$T/p.yaml
write_pipeline "$P"

# --- keys ------------------------------------------------------------------
k1=$(key chairs "$P")
k2=$(key chairs "$P")
check "key is 64 hex digits" eval '[[ "$k1" =~ ^[0-9a-f]{64}$ ]]'
check "same pipeline twice, same key" test "$k1" = "$k2"

# the same pipeline written differently: order, flow/block style, quotes,
# comments and whitespace do not matter; values mean the same after typing
cat >"$T/q.yaml" <<'YAML'
# reformatted
pipeline:   small
vars:
  seed: 3      # order of vars differs
  n: "4"
steps:
  count:
    in:
      meshes: chairs.meshes
    params:
      mult: '2'
    stage: tcount
  tables: {stage: synth, params: {count: 3, kind: table_short, test_fraction: 0.20}}
  chairs:
    params:
      seed: ${seed}
      counterparts: no
      count: ${n}
      kind: armchair
    stage: synth
YAML
for s in chairs tables count; do
    check "reformatted pipeline keeps the key of $s" test "$(key $s "$P")" = "$(key $s "$T/q.yaml")"
done

kc=$(key count "$P")
kt=$(key tables "$P")
check "a param change changes the step's key" test "$(key chairs "$P" --set chairs.count=5)" != "$k1"
check "... and the key of what it feeds" test "$(key count "$P" --set chairs.count=5)" != "$kc"
check "... but not an unrelated step's" test "$(key tables "$P" --set chairs.count=5)" = "$kt"
check "a var change reaches the steps that use it" test "$(key chairs "$P" --set n=5)" = "$(key chairs "$P" --set chairs.count=5)"
check "a downstream param change leaves upstream keys" test "$(key chairs "$P" --set count.mult=3)" = "$k1"
check "setting a param to its default keeps the key" test "$(key chairs "$P" --set chairs.segments=16)" = "$k1"

# a changed stage binary: a copy of tcount with one more comment line
mkdir -p "$T/altbin"
cp "$ROOT"/tests/runner/stages/* "$T/altbin/"
echo "# changed" >>"$T/altbin/trishift-tcount"
check "a changed binary changes its steps' keys" test "$(TRISHIFT_PATH=$T/altbin key count "$P")" != "$kc"
check "... and not other stages' keys" test "$(TRISHIFT_PATH=$T/altbin key chairs "$P")" = "$k1"

# --- run, cache, rerun -------------------------------------------------------
"$TS" run "$P" >"$T/run1.out" 2>"$T/run1.err"
check "first run succeeds" test $? = 0
r1=$(last_run)
check "first run ran every step" test "$(status_of "$r1" chairs)$(status_of "$r1" tables)$(status_of "$r1" count)" = "ranranran"
check "run prints where outputs are" contains "$T/run1.out" "count.summary"$'\t'"$TRISHIFT_STORE/store/$kc/summary"
check "stored output is right" test "$(cat "$TRISHIFT_STORE/store/$kc/summary")" = 8
check "store entry has a manifest" contains "$TRISHIFT_STORE/store/$k1/MANIFEST" "meshes/index.tsv"
check "no work folder left behind" test -z "$(ls "$TRISHIFT_STORE/work")"
"$TS" run "$P" >/dev/null 2>"$T/run2.err"
r2=$(last_run)
check "second run is all cached" test "$(status_of "$r2" chairs)$(status_of "$r2" tables)$(status_of "$r2" count)" = "cachedcachedcached"
"$TS" status "$P" >"$T/status"
check "status says cached" test "$(grep -c ' cached ' "$T/status")" = 3

# only the changed step and what depends on it rerun
"$TS" run "$P" --set chairs.count=5 >/dev/null 2>&1
r3=$(last_run)
check "param change: changed step reruns" test "$(status_of "$r3" chairs)" = ran
check "param change: downstream reruns" test "$(status_of "$r3" count)" = ran
check "param change: unrelated step cached" test "$(status_of "$r3" tables)" = cached
check "param change: new result" test "$(cat "$TRISHIFT_STORE/store/$(key count "$P" --set chairs.count=5)/summary")" = 10
"$TS" run "$P" --set count.mult=3 >/dev/null 2>&1
r4=$(last_run)
check "downstream param change: upstream cached" test "$(status_of "$r4" chairs)$(status_of "$r4" count)" = cachedran

# status explains why a step is stale
"$TS" status "$P" --set chairs.seed=9 >"$T/status"
check "status names the changed param" contains "$T/status" "param seed 3 -> 9"
check "status names the changed input downstream" contains "$T/status" "input meshes changed (chairs.meshes)"
TRISHIFT_PATH=$T/altbin "$TS" status "$P" >"$T/status"
check "status names a changed binary" contains "$T/status" "binary trishift-tcount changed"
"$TS" status "$P" --set tables.count=9 --set n=7 >"$T/status"
grep -q '^  tables.*stale.*param count 3 -> 9' "$T/status"
check "status line per step with state and reason" test $? = 0

# --- corrupted and deleted outputs --------------------------------------------
ply=$(ls "$TRISHIFT_STORE/store/$k1/meshes/meshes/"*.ply | head -1)
orig=$(sha256sum <"$ply")
chmod u+w "$ply"
printf '\x55' | dd of="$ply" bs=1 seek=300 conv=notrunc status=none
"$TS" status "$P" >"$T/status"
check "status sees a flipped byte" contains "$T/status" "sha256 mismatch"
"$TS" run "$P" >/dev/null 2>"$T/err"
r5=$(last_run)
check "flipped byte: step rebuilt" test "$(status_of "$r5" chairs)" = ran
check "flipped byte: reason recorded" test -n "$(sqlite3 "$TRISHIFT_STORE/provenance.db" "SELECT reason FROM steps WHERE run_id=$r5 AND name='chairs' AND reason LIKE '%verification%'")"
check "flipped byte: file restored" test "$(sha256sum <"$ply")" = "$orig"
check "flipped byte: downstream still cached (same key, same content)" test "$(status_of "$r5" count)" = cached
rm "$TRISHIFT_STORE/store/$kc/summary"
"$TS" run "$P" >/dev/null 2>&1
check "deleted output: rebuilt" test "$(status_of "$(last_run)" count)" = ran -a -f "$TRISHIFT_STORE/store/$kc/summary"
rm "$TRISHIFT_STORE/store/$kt/MANIFEST"
"$TS" run "$P" >/dev/null 2>&1
check "entry without a manifest is not trusted" test "$(status_of "$(last_run)" tables)" = ran
chmod u+w "$TRISHIFT_STORE/store/$kt/meshes"
echo stray >"$TRISHIFT_STORE/store/$kt/meshes/extra.txt"
"$TS" status "$P" >"$T/status"
check "status sees a file added to a store entry" contains "$T/status" "meshes/extra.txt is not in its MANIFEST (an added file)"
"$TS" run "$P" >/dev/null 2>&1
check "... and the next run rebuilds the entry, without the stray file" eval 'test "$(status_of "$(last_run)" tables)" = ran && test ! -e "$TRISHIFT_STORE/store/$kt/meshes/extra.txt"'

# --- --force and --only ---------------------------------------------------------
"$TS" run "$P" --force tables >/dev/null 2>&1
r6=$(last_run)
check "--force reruns that step only" test "$(status_of "$r6" tables)$(status_of "$r6" chairs)" = rancached
"$TS" run "$P" --only chairs --set n=6 >/dev/null 2>&1
r7=$(last_run)
check "--only runs the step" test "$(status_of "$r7" chairs)" = ran
check "--only skips the rest" test -z "$(status_of "$r7" count)$(status_of "$r7" tables)"

# --- a failing step ----------------------------------------------------------------
TCOUNT_FAIL=2 "$TS" run "$P" --set count.mult=7 >/dev/null 2>"$T/err"
rc=$?
check "a failed step fails the run (exit 1)" test $rc = 1
check "failure message names the step and exit code" contains "$T/err" "[count] FAILED: exit 2 (bad input)"
check "failure shows the stage's own message" contains "$T/err" "tcount: failing with exit 2 as asked"
kf=$(key count "$P" --set count.mult=7)
check "failed step publishes nothing" test ! -e "$TRISHIFT_STORE/store/$kf"
"$TS" status "$P" --set count.mult=7 >"$T/status"
check "status points at the failed attempt's log" contains "$T/status" "last attempt failed"
"$TS" run "$P" --set count.mult=7 >/dev/null 2>&1
check "after a failure the next run starts clean and succeeds" test "$(status_of "$(last_run)" count)" = ran

# --- log, report, lineage, gc ----------------------------------------------------------
"$TS" log >"$T/log"
check "log lists runs" contains "$T/log" "small"
"$TS" log "$r1" >"$T/log1"
check "log RUN lists steps with status and peak RSS" eval 'contains "$T/log1" "chairs" && contains "$T/log1" "rss_kb" && contains "$T/log1" "ran"'
"$TS" report last >"$T/report"
check "report is a Markdown table with metrics" eval 'contains "$T/report" "| step | stage | status |" && contains "$T/report" "rows="'
"$TS" lineage "$TRISHIFT_STORE/store/$kc/summary" >"$T/lineage"
check "lineage walks back to synth" eval 'contains "$T/lineage" "step count (stage tcount)" && contains "$T/lineage" "<- meshes = chairs.meshes" && contains "$T/lineage" "step chairs (stage synth)"'
check "lineage shows params" contains "$T/lineage" "kind=armchair"
"$TS" lineage /etc/passwd 2>"$T/err"
check "lineage outside the store: exit 2" test $? = 2
n_before=$(ls "$TRISHIFT_STORE/store" | wc -l)
"$TS" gc --dry-run "$P" >"$T/gc"
check "gc --dry-run removes nothing" test "$(ls "$TRISHIFT_STORE/store" | wc -l)" = "$n_before"
"$TS" gc "$P" >"$T/gc"
check "gc keeps the pipeline's current keys" test -d "$TRISHIFT_STORE/store/$k1" -a -d "$TRISHIFT_STORE/store/$kc" -a -d "$TRISHIFT_STORE/store/$kt"
check "gc removes the rest" test "$(ls "$TRISHIFT_STORE/store" | wc -l)" = 3
"$TS" run "$P" >/dev/null 2>&1
check "after gc the pipeline is still all cached" test "$(status_of "$(last_run)" count)" = cached
# a partial run after a complete one (--only, another param): gc without a
# pipeline file keeps the complete run's outputs as well as the partial one's
"$TS" run "$P" --only count --set count.mult=7 >/dev/null 2>&1
"$TS" gc >"$T/gc2"
check "gc after an --only run keeps what the last complete run used" test -d "$TRISHIFT_STORE/store/$k1" -a -d "$TRISHIFT_STORE/store/$kc" -a -d "$TRISHIFT_STORE/store/$kt"
check "... and what the --only run made" test -d "$TRISHIFT_STORE/store/$(key count "$P" --set count.mult=7)"

# --- a provenance write that fails fails the run and rewrites no history -------
# another process holds the database's write lock for longer than the runner's
# busy wait (a barrier line says when it has it: no race with a timer)
db=$TRISHIFT_STORE/provenance.db
before=$(sqlite3 "$db" "SELECT group_concat(id || ':' || run_id || ':' || name || ':' || status, ',') FROM steps")
( echo "BEGIN IMMEDIATE;"; echo "INSERT INTO runs(pipeline, status) VALUES('lock-holder', 'x');"; echo ".print locked"; sleep 4; echo "ROLLBACK;" ) \
    | sqlite3 "$db" >"$T/lock.out" 2>&1 &
holder=$!
for _ in $(seq 1 200); do grep -q locked "$T/lock.out" 2>/dev/null && break; sleep 0.05; done
TRISHIFT_DB_BUSY_MS=100 "$TS" run "$P" >"$T/locked.out" 2>&1
rc=$?
wait $holder
check "the database locked past the busy wait: the run exits 1 naming provenance" eval '[ $rc = 1 ] && contains "$T/locked.out" "provenance"'
after=$(sqlite3 "$db" "SELECT group_concat(id || ':' || run_id || ':' || name || ':' || status, ',') FROM steps")
check "... and every earlier step row is as it was" test "$before" = "$after"

# --- a runner killed with -9: log says killed without writing; the next run reaps it
# (in a store of its own, so the later tests' "last run" stays theirs)
(
export TRISHIFT_STORE=$T/held
hdb=$TRISHIFT_STORE/provenance.db
cat >"$T/held.yaml" <<'YAML'
pipeline: held
steps:
  slow: {stage: tslow, params: {steps: 5, label: held}}
YAML
TSLOW_HOLD=$T/never TSLOW_LOG=$T/held.log "$TS" run "$T/held.yaml" >/dev/null 2>&1 &
runner=$!
for _ in $(seq 1 200); do grep -q '^start' "$T/held.log" 2>/dev/null && break; sleep 0.05; done
kill -9 $runner
wait $runner 2>/dev/null
hr=$(last_run)
"$TS" log >"$T/logk"
"$TS" log "$hr" >"$T/logk1"
check "log lists a run whose runner is gone as killed" eval 'grep -qE "^$hr +held .* killed " "$T/logk"'
check "... and log RUN says so" contains "$T/logk1" "killed (its runner is gone; recorded as running)"
check "... without writing: the record still says running" test "$(sqlite3 "$hdb" "SELECT status FROM runs WHERE id=$hr")" = running
TSLOW_LOG=$T/held.log "$TS" run "$T/held.yaml" >/dev/null 2>&1
check "... until the next run reaps it (killed)" test "$(sqlite3 "$hdb" "SELECT status FROM runs WHERE id=$hr")" = killed
)

# --- small command-line fixes -------------------------------------------------
"$TS" log 999 2>"$T/log999"
rc=$?
check "log of a missing run: exit 2, said once ('trishift log: no run 999')" eval '[ $rc = 2 ] && contains "$T/log999" "trishift log: no run 999" && lacks "$T/log999" "log: log:"'
st2=$TRISHIFT_STORE
( unset TRISHIFT_STORE; cd "$T" && "$TS" log --store "$st2" >"$T/logafter" 2>&1 )
rc=$?
check "--store after the command is accepted" eval '[ $rc = 0 ] && contains "$T/logafter" "small"'

# --- a store this process cannot write: every command that only reads works --
# as root without the capabilities that override file permissions, so the
# read-only bits hold wherever the repository and the store are
as_nobody() { setpriv --bounding-set=-dac_override,-dac_read_search,-fowner "$TS" "$@"; }
chmod -R a+rX,a-w "$TRISHIFT_STORE"
ls -R "$TRISHIFT_STORE" >"$T/ro.before"
as_nobody status "$P" >"$T/ro.status" 2>&1
rc=$?
check "read-only store: status works (exit 0, the steps listed)" eval '[ $rc = 0 ] && contains "$T/ro.status" "cached"'
as_nobody log >"$T/ro.log" 2>&1
rc=$?
check "read-only store: log works" eval '[ $rc = 0 ] && contains "$T/ro.log" "small"'
as_nobody report >"$T/ro.report" 2>&1
rc=$?
check "read-only store: report works" eval '[ $rc = 0 ] && contains "$T/ro.report" "tcount"'
as_nobody lineage "$TRISHIFT_STORE/store/$kc/summary" >"$T/ro.lineage" 2>&1
rc=$?
check "read-only store: lineage works" eval '[ $rc = 0 ] && contains "$T/ro.lineage" "step chairs (stage synth)"'
as_nobody gc --dry-run "$P" >"$T/ro.gc" 2>&1
rc=$?
check "read-only store: gc --dry-run works" eval '[ $rc = 0 ] && contains "$T/ro.gc" "would remove"'
as_nobody gc "$P" >"$T/ro.gc2" 2>&1
rc=$?
check "read-only store: gc fails naming what it could not remove (exit 3), and removes nothing" eval '[ $rc = 3 ] && contains "$T/ro.gc2" "could not be removed" && ls -R "$TRISHIFT_STORE" | cmp -s - "$T/ro.before"'
check "read-only store: nothing was created in it" test -z "$(find "$TRISHIFT_STORE" -newer "$T/ro.before" -not -path "$TRISHIFT_STORE")"
chmod -R u+w "$TRISHIFT_STORE"

# --- the run's own progress: steps done of all, elapsed, an ETA from earlier runs --
"$TS" run "$P" --force chairs --force count >"$T/prog.out" 2>&1
check "the runner says how many steps are done, and the time elapsed" contains "$T/prog.out" "run: 3/3 steps done"
check "... with the step time left, from the steps' earlier runs" eval 'grep -q "^run: [12]/3 steps done, .* elapsed, about .* of step time left (from earlier runs)" "$T/prog.out"'
