#!/usr/bin/env bash
# Interrupted steps resume: kill -9 of the runner or of the stage, SIGINT to
# the runner; a resumed result equals an uninterrupted one; two runners on
# one store build each key once and both succeed; -j runs steps in parallel.
. "$(dirname "$0")/lib.sh"
export TSLOW_LOG=$T/tslow.log
cat >"$T/slow.yaml" <<'YAML'
pipeline: slow
steps:
  slow: {stage: tslow, params: {steps: 40, label: a}}
  after: {stage: tslow, in: {upstream: slow.out}, params: {steps: 2, label: b}}
YAML
ks=$(key slow "$T/slow.yaml")
work=$TRISHIFT_STORE/work/$ks

wait_for_steps() { # wait until the slow step has done at least $1 steps
    for _ in $(seq 1 400); do
        [ -f "$work/scratch/state" ] && [ "$(cat "$work/scratch/state" 2>/dev/null || echo 0)" -ge "$1" ] && return 0
        sleep 0.02
    done
    return 1
}

# --- kill -9 the runner: the stage checkpoints (SIGTERM from its dead parent) ---
"$TS" run "$T/slow.yaml" >/dev/null 2>&1 &
runner=$!
wait_for_steps 5
check "slow step started" test $? = 0
{ kill -9 $runner; wait $runner; } 2>/dev/null
wait $runner 2>/dev/null
for _ in $(seq 1 100); do pgrep -f "trishift-tslow.*$ks" >/dev/null || break; sleep 0.05; done
check "the stage does not outlive a killed runner" test -z "$(pgrep -f "trishift-tslow.*$ks")"
check "the work folder is kept" test -d "$work/scratch"
check "nothing published" test ! -e "$TRISHIFT_STORE/store/$ks"
"$TS" status "$T/slow.yaml" >"$T/status"
check "status says partial" contains "$T/status" "partial"
: >"$TSLOW_LOG"
"$TS" run "$T/slow.yaml" >/dev/null 2>"$T/err"
check "the next run succeeds" test $? = 0
r=$(last_run)
check "provenance marks the killed run" test "$(sqlite3 "$TRISHIFT_STORE/provenance.db" "SELECT status FROM runs WHERE id=$((r - 1))")" = killed
check "the step was resumed, not restarted" test "$(status_of "$r" slow)" = resumed
reason=$(sqlite3 "$TRISHIFT_STORE/provenance.db" "SELECT reason FROM steps WHERE run_id=$r AND name='slow' ORDER BY id DESC LIMIT 1")
check "provenance says why it ran: resumed, not new" eval 'grep -q "^resumed: interrupted earlier" <<<"$reason"'
from=$(sed -n 's/^resume from //p' "$TSLOW_LOG" | head -1)
check "the stage continued from its checkpoint" test -n "$from" -a "${from:-0}" -ge 5
check "resumed output is right" test "$(cat "$TRISHIFT_STORE/store/$ks/out")" = "label=a steps=40"
cp "$TRISHIFT_STORE/store/$ks/out" "$T/resumed.out"
"$TS" run "$T/slow.yaml" --force slow >/dev/null 2>&1
check "resumed output equals an uninterrupted run" cmp -s "$T/resumed.out" "$TRISHIFT_STORE/store/$ks/out"

# --- kill -9 the stage itself ---------------------------------------------------
"$TS" run "$T/slow.yaml" --set slow.label=k >"$T/out" 2>"$T/err" &
runner=$!
ks=$(key slow "$T/slow.yaml" --set slow.label=k)
work=$TRISHIFT_STORE/work/$ks
wait_for_steps 5
pkill -9 -f "trishift-tslow.*$ks"
wait $runner
rc=$?
check "a killed stage fails the run" test $rc = 1
check "the runner says it was killed" contains "$T/err" "killed by signal 9"
: >"$TSLOW_LOG"
"$TS" run "$T/slow.yaml" --set slow.label=k >/dev/null 2>&1
check "after kill -9 of the stage the next run resumes" test "$(status_of "$(last_run)" slow)" = resumed
check "... from where it was" grep -q '^resume from [1-9]' "$TSLOW_LOG"

# --- exit 3 (an internal error: a full disk) of a resumable stage: its work is kept and resumed ---
: >"$TSLOW_LOG"
TSLOW_FAIL_AT=6 "$TS" run "$T/slow.yaml" --set slow.label=f >"$T/out" 2>"$T/err"
rc=$?
ks=$(key slow "$T/slow.yaml" --set slow.label=f)
check "a stage's exit 3 fails the run, saying the work is kept" eval 'test $rc = 1 && contains "$T/err" "its finished work is kept and the next run resumes it"'
check "... and leaves no FAILED marker" test ! -e "$TRISHIFT_STORE/work/$ks/FAILED"
"$TS" run "$T/slow.yaml" --set slow.label=f >/dev/null 2>"$T/err"
rc=$?
reason=$(sqlite3 "$TRISHIFT_STORE/provenance.db" "SELECT reason FROM steps WHERE run_id=$(last_run) AND name='slow' ORDER BY id DESC LIMIT 1")
check "the next run resumes it from step 6, saying it failed earlier" eval 'test $rc = 0 && grep -q "^resume from 6" "$TSLOW_LOG" && grep -q "^resumed: failed earlier (exit 3" <<<"$reason"'

# --- a resume at another thread count: a stage whose bytes depend on it starts over ---
"$TS" run "$T/slow.yaml" --set slow.label=t --threads 1 >"$T/out" 2>"$T/err" &
runner=$!
ks=$(key slow "$T/slow.yaml" --set slow.label=t)
work=$TRISHIFT_STORE/work/$ks
wait_for_steps 5
pkill -9 -f "trishift-tslow.*$ks"
wait $runner
: >"$TSLOW_LOG"
"$TS" run "$T/slow.yaml" --set slow.label=t --threads 2 >/dev/null 2>"$T/err"
reason=$(sqlite3 "$TRISHIFT_STORE/provenance.db" "SELECT reason FROM steps WHERE run_id=$(last_run) AND name='slow' ORDER BY id DESC LIMIT 1")
check "interrupted at --threads 1, run at --threads 2: started over, saying why" eval 'grep -q "^restarted: the interrupted attempt ran with threads=1 ranks=1, this run has threads=2" <<<"$reason" && grep -q "^start" "$TSLOW_LOG" && ! grep -q "^resume" "$TSLOW_LOG"'
check "... and the same count resumes as before (the kill -9 case above)" test "$(status_of "$(last_run)" slow)" = ran

# --- SIGINT to the runner: stages are asked to checkpoint, exit 75 ---------------------
"$TS" run "$T/slow.yaml" --set slow.label=i >/dev/null 2>"$T/int.err" &
runner=$!
ks=$(key slow "$T/slow.yaml" --set slow.label=i)
work=$TRISHIFT_STORE/work/$ks
wait_for_steps 3
kill -INT $runner
wait $runner
check "SIGINT: the runner exits 75" test $? = 75
check "SIGINT: the step is recorded as interrupted" test "$(status_of "$(last_run)" slow)" = interrupted
check "... and the summary counts it as interrupted, not failed" contains "$T/int.err" ": 0 ran, 0 resumed, 0 cached, 0 failed, 1 interrupted"
"$TS" log >"$T/int.log"
check "... as log's run list does" eval 'grep -qE "^$(last_run) +slow .* interrupted +0 +0 +0 +0 +1 " "$T/int.log"'
"$TS" run "$T/slow.yaml" --set slow.label=i >/dev/null 2>"$T/res.err"
check "SIGINT: the next run resumes" test "$(status_of "$(last_run)" slow)" = resumed
"$TS" log >"$T/res.log"
check "... the summary and log's run list agree: 1 ran (the step after it), 1 resumed" eval 'contains "$T/res.err" ": 1 ran, 1 resumed, 0 cached, 0 failed, 0 interrupted" && grep -qE "^$(last_run) +slow .* ok +1 +1 +0 +0 +0 " "$T/res.log"'

# --- a synth step killed mid-way resumes with identical output ---------------------------
cat >"$T/synth.yaml" <<'YAML'
pipeline: big
steps:
  chairs: {stage: synth, params: {kind: chair, count: 400, segments: 96, counterparts: true}}
YAML
kc=$(key chairs "$T/synth.yaml")
"$TS" run "$T/synth.yaml" >/dev/null 2>&1 &
runner=$!
for _ in $(seq 1 500); do
    n=$(cat "$TRISHIFT_STORE/work/$kc/out/meshes.partial/.done.tsv" 2>/dev/null | wc -l)
    [ "$n" -gt 30 ] && break
    sleep 0.01
done
{ kill -9 $runner; wait $runner; } 2>/dev/null
wait $runner 2>/dev/null
check "synth killed mid-way left a partial output" test -d "$TRISHIFT_STORE/work/$kc/out/meshes.partial" -a ! -e "$TRISHIFT_STORE/store/$kc"
"$TS" run "$T/synth.yaml" >/dev/null 2>&1
check "synth resumed" test "$(status_of "$(last_run)" chairs)" = resumed
check "synth said how much was done" grep -q "resuming: [0-9]* of 800 shapes already done" "$TRISHIFT_STORE/store/$kc/log.txt"
( cd "$TRISHIFT_STORE/store/$kc" && find meshes counterparts -type f | sort | xargs sha256sum ) >"$T/resumed.sum"
"$BIN/trishift-synth" --out meshes="$T/ref/meshes" --out counterparts="$T/ref/counterparts" --param kind=chair --param count=400 \
    --param segments=96 --param counterparts=true --progress none >/dev/null
( cd "$T/ref" && find meshes counterparts -type f | sort | xargs sha256sum ) >"$T/ref.sum"
check "resumed synth output equals an uninterrupted run, file by file" cmp -s "$T/resumed.sum" "$T/ref.sum"

# --- two runners on one store -------------------------------------------------------
cat >"$T/two.yaml" <<'YAML'
pipeline: two
steps:
  s1: {stage: tslow, params: {steps: 15, label: two}}
  s2: {stage: tslow, in: {upstream: s1.out}, params: {steps: 3, label: two2}}
YAML
: >"$TSLOW_LOG"
# wait_for SECONDS COMMAND...: until the command succeeds, at most SECONDS
wait_for() {
    local n=$(($1 * 20))
    shift
    while [ $n -gt 0 ]; do "$@" && return 0; sleep 0.05; n=$((n - 1)); done
    return 1
}
starts() { [ "$(grep -c '^start' "$TSLOW_LOG")" -ge "$1" ]; }
# the first runner's step holds its key until the second runner says it waits for it
rm -f "$T/release"
TSLOW_HOLD=$T/release "$TS" run "$T/two.yaml" >"$T/a.out" 2>"$T/a.err" &
a=$!
wait_for 30 starts 1
TSLOW_HOLD=$T/release "$TS" run "$T/two.yaml" >"$T/b.out" 2>"$T/b.err" &
b=$!
wait_for 30 grep -qs "waiting: another runner" "$T/b.err" # -s: the file may not be there yet
"$TS" status "$T/two.yaml" >"$T/st.out" 2>&1
check "status shows the held step as running (it looks at the key lock)" eval 'grep -q "^  s1  *running " "$T/st.out"'
touch "$T/release"
wait $a
ra=$?
wait $b
rb=$?
check "two concurrent runners both succeed" test "$ra$rb" = 00
check "each key was executed once" test "$(grep -c '^start' "$TSLOW_LOG")" = 2
check "the second runner waited for the first's key" grep -q "waiting: another runner" "$T/b.err"
check "both print the same outputs" cmp -s "$T/a.out" "$T/b.out"
check "the database is intact" test "$(sqlite3 "$TRISHIFT_STORE/provenance.db" 'PRAGMA integrity_check')" = ok
check "the database is in WAL mode" test "$(sqlite3 "$TRISHIFT_STORE/provenance.db" 'PRAGMA journal_mode')" = wal

# --- -j runs independent steps at the same time ---------------------------------------
cat >"$T/par.yaml" <<'YAML'
pipeline: par
steps:
  p1: {stage: tslow, params: {steps: 12, label: p1}}
  p2: {stage: tslow, params: {steps: 12, label: p2}}
YAML
: >"$TSLOW_LOG"
# with -j 2 both steps start while the first is held; the barrier opens only once both have
rm -f "$T/release"
TSLOW_HOLD=$T/release "$TS" run "$T/par.yaml" -j 2 >/dev/null 2>&1 &
r=$!
wait_for 30 starts 2
both=$?
touch "$T/release"
wait $r
check "-j 2 runs both steps" test "$(grep -c '^start' "$TSLOW_LOG")" = 2
check "-j 2 runs independent steps at the same time (both started while the first was held)" test $both = 0
# the second step starts before the first one ends
overlap() { awk '/^start/ { s[++ns] = $2 } /^end/ { e[++ne] = $2 } END { exit !(s[2] < e[1]) }' "$TSLOW_LOG"; }
: >"$TSLOW_LOG"
rm -f "$T/release"
TSLOW_HOLD=$T/release "$TS" run "$T/par.yaml" -j 1 --force p1 --force p2 >/dev/null 2>&1 &
r=$!
wait_for 30 starts 1
touch "$T/release"
wait $r
check "-j 1 runs them one after the other (the second starts after the held first ends)" eval '! overlap'
check "--force of two steps reruns both" test "$(grep -c '^start' "$TSLOW_LOG")" = 2

# --- --threads is the budget of the steps running at once ---------------------------------
: >"$TSLOW_LOG"
rm -f "$T/release"
TSLOW_HOLD=$T/release "$TS" run "$T/par.yaml" -j 2 --threads 4 --force p1 --force p2 >"$T/share.out" 2>&1 &
r=$!
wait_for 30 starts 2
both=$?
touch "$T/release"
wait $r
check "-j 2 --threads 4: both steps run at once, each given 2 threads" eval 'test $both = 0 && test "$(grep -c "^start .* threads=2 " "$TSLOW_LOG")" = 2'
check "... the runner says each got 2 of 4" eval 'test "$(grep -c "(2 of 4 threads)" "$T/share.out")" = 2'
"$TS" log last >"$T/share.log" 2>&1
check "... and log has a threads column with 2 for each" eval 'grep -q " threads  reason" "$T/share.log" && test "$(grep -cE "^  p[12] .* 2  [a-z]" "$T/share.log")" = 2'
: >"$TSLOW_LOG"
"$TS" run "$T/par.yaml" -j 2 --threads 3 --force p1 --force p2 >/dev/null 2>&1
check "-j 2 --threads 3: each step gets 1 (the share is 3 / 2, whole threads)" test "$(grep -c "^start .* threads=1 " "$TSLOW_LOG")" = 2
: >"$TSLOW_LOG"
"$TS" run "$T/par.yaml" --force p1 --force p2 >/dev/null 2>&1
check "no --threads: each step gets 1" test "$(grep -c "^start .* threads=1 " "$TSLOW_LOG")" = 2
# a step that asks for the whole budget runs alone
cat >"$T/par2.yaml" <<'YAML'
pipeline: par2
steps:
  p1: {stage: tslow, params: {steps: 12, label: q1}, resources: {cpus: 2}}
  p2: {stage: tslow, params: {steps: 12, label: q2}}
YAML
: >"$TSLOW_LOG"
"$TS" run "$T/par2.yaml" -j 2 --threads 2 >/dev/null 2>&1
check "-j 2 --threads 2 with a step of cpus 2: it gets 2, the other 1, and they never overlap" eval 'grep -q "threads=2 label=q1" "$TSLOW_LOG" && grep -q "threads=1 label=q2" "$TSLOW_LOG" && ! overlap'
: >"$TSLOW_LOG"
"$TS" run "$T/par2.yaml" -j 2 --threads 8 --force p1 --force p2 >/dev/null 2>&1
check "... with a budget of 8 it gets its 2 (its cpus, not the share of 4)" grep -q "threads=2 label=q1" "$TSLOW_LOG"

# --- a store that is not there is not made by the commands that only read one ---------------
"$TS" --store "$T/no-such-store" status "$T/two.yaml" >"$T/ns.out" 2>&1
rc=$?
check "status on a mistyped --store: exit 2, says so" eval 'test $rc = 2 && grep -q "no store at $T/no-such-store" "$T/ns.out"'
check "... and creates nothing" test ! -e "$T/no-such-store"
"$TS" --store "$T/no-such-store" log >/dev/null 2>&1
rc=$?
check "log on a mistyped --store: exit 2, creates nothing" eval 'test $rc = 2 && test ! -e "$T/no-such-store"'
