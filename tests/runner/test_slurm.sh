#!/usr/bin/env bash
# The Slurm executor on a one-node cluster the test starts itself
# (slurm-cluster.sh): the same keys and bytes as the local executor, job ids
# and nodes in provenance, a failing step's dependants never run, SIGTERM of
# the runner checkpoints the job and the next run resumes it, a runner killed
# with -9 leaves a job (or a job array's tasks) the next run adopts instead
# of running twice, a local and a Slurm runner on one store do no double
# work, resources reach sbatch.
# Every wait has a timeout.
. "$(dirname "$0")/lib.sh"
C=$T/cluster
# a start that fails half-way (slurmd aborting, as hwloc does on a root without /sys)
# stops the slurmctld it started and names the cause from slurmd's output
mkdir -p "$T/fakebin"
printf '#!/bin/sh\necho "slurmd: fatal: hwloc_topology_load() failed: no /sys" >&2\nexit 1\n' >"$T/fakebin/slurmd"
chmod +x "$T/fakebin/slurmd"
PATH=$T/fakebin:$PATH TS_SLURM_PORT=16917 bash "$ROOT/tests/runner/slurm-cluster.sh" start "$T/failing" >"$T/failing.log" 2>&1
rc=$?
check "slurm-cluster: a slurmd that aborts fails the start, naming the cause from its log" eval 'test $rc = 1 && grep -q "slurmd did not start" "$T/failing.log" && grep -q "hwloc_topology_load" "$T/failing.log"'
check "... and stops the slurmctld it started" eval '! pgrep -f "slurmctld -c" >/dev/null'
# the trap first: a start that fails half-way leaves nothing running either
trap 'bash "$ROOT/tests/runner/slurm-cluster.sh" stop "$C" >/dev/null 2>&1; [ -n "${KEEP_T:-}" ] || rm -rf "$T"' EXIT
if ! bash "$ROOT/tests/runner/slurm-cluster.sh" start "$C" >"$T/cluster.log" 2>&1; then
    echo "FAIL slurm: the test cluster did not start: $(tail -5 "$T/cluster.log" | tr '\n' ' ')"
    exit 1
fi
export SLURM_CONF=$C/slurm.conf TRISHIFT_SLURM_POLL_S=0.2
cd "$T"

# wait_for SECONDS COMMAND...: until the command succeeds, at most SECONDS
wait_for() {
    local n=$(($1 * 10))
    shift
    while [ $n -gt 0 ]; do "$@" && return 0; sleep 0.1; n=$((n - 1)); done
    return 1
}
job_running() { [ -n "$(timeout 10 squeue -h -t RUNNING -o %i 2>/dev/null)" ]; }
state_at_least() { [ -f "$1" ] && [ "$(cat "$1" 2>/dev/null || echo 0)" -ge "$2" ]; }

write_pipeline p.yaml
TRISHIFT_STORE=$T/local "$TS" run p.yaml >local.txt 2>&1
check "the small pipeline runs locally" test $? = 0
timeout 300 "$TS" run p.yaml --executor slurm >slurm.txt 2>&1
check "the small pipeline runs under --executor slurm" test $? = 0
for s in chairs tables count; do
    k=$(key "$s" p.yaml)
    check "slurm: step $s has the local run's key and output bytes" diff -r -x log.txt -x MANIFEST -x metrics.yaml "$T/local/store/$k" "$TRISHIFT_STORE/store/$k"
done
jobs=$(sqlite3 "$TRISHIFT_STORE/provenance.db" "SELECT count(*) FROM step_jobs j JOIN steps s ON s.id=j.step_id WHERE s.run_id=$(last_run) AND j.executor='slurm' AND j.job_id > 0 AND j.node='localhost'")
check "slurm: provenance records each job's id and node" test "$jobs" = 3
check "slurm: the stage's output streams into the step's log" contains "$TRISHIFT_STORE/store/$(key count p.yaml)/log.txt" "counted 4 rows"
timeout 60 "$TS" run p.yaml --executor slurm >again.txt 2>&1
check "slurm: a second run is all cached" contains again.txt "0 ran, 0 resumed, 3 cached"

# a failing step: the run exits 1 with its log tail; its dependant never runs
cat >f.yaml <<'YAML'
pipeline: failing
steps:
  chairs: {stage: synth, params: {kind: armchair, count: 2}}
  bad: {stage: tcount, in: {meshes: chairs.meshes}, params: {mult: 3}}
  after: {stage: tmerge, in: {parts: [bad.summary]}}
YAML
TCOUNT_FAIL=3 timeout 120 "$TS" run f.yaml --executor slurm >fail.txt 2>&1
check "slurm: a failing step fails the run (exit 1)" test $? = 1
check "slurm: ... showing the end of its log" contains fail.txt "failing with exit 3 as asked"
check "slurm: ... and its dependant never ran" test -z "$(status_of "$(last_run)" after)"

# SIGTERM of the runner: the job checkpoints (exit 75); the next run resumes it
cat >s.yaml <<'YAML'
pipeline: slow
steps:
  slow: {stage: tslow, params: {steps: 400, label: term}}
YAML
export TSLOW_LOG=$T/tslow-term.log
timeout 120 "$TS" run s.yaml --executor slurm >term1.txt 2>&1 &
runner=$!
W=$TRISHIFT_STORE/work/$(key slow s.yaml)/scratch/state
wait_for 60 state_at_least "$W" 5
check "slurm: the slow job runs" state_at_least "$W" 5
kill -TERM $runner
wait $runner
rc=$?
check "slurm: SIGTERM of the runner ends it with 75" test $rc = 75
check "slurm: ... after the job checkpointed (interrupted, resumable)" contains term1.txt "interrupted (exit 75), resumable"
timeout 120 "$TS" run s.yaml --executor slurm >term2.txt 2>&1
rc=$?
check "slurm: the next run resumes the job" eval 'test $rc = 0 && grep -q "^resume from [1-9]" "$TSLOW_LOG"'

# kill -9 of the runner: the job goes on; the next run adopts it, nothing runs twice
sed 's/label: term/label: adopt/' s.yaml >k.yaml
export TSLOW_LOG=$T/tslow-adopt.log
"$TS" run k.yaml --executor slurm >kill1.txt 2>&1 &
runner=$!
W=$TRISHIFT_STORE/work/$(key slow k.yaml)/scratch/state
wait_for 60 state_at_least "$W" 5
kill -9 $runner
wait $runner 2>/dev/null
check "slurm: the job outlives a runner killed with -9" job_running
timeout 120 "$TS" run k.yaml --executor slurm >kill2.txt 2>&1
check "slurm: the next run exits 0" test $? = 0
check "slurm: ... adopting the job the dead runner left" contains kill2.txt "adopted slurm job"
check "slurm: ... which ran once, never resumed or restarted" test "$(grep -c '^start' "$TSLOW_LOG")-$(grep -c '^resume' "$TSLOW_LOG")" = "1-0"

# a local and a Slurm runner on one store: the key lock makes one wait for the other
sed 's/label: term/label: both/; s/steps: 400/steps: 80/' s.yaml >d.yaml
export TSLOW_LOG=$T/tslow-both.log
timeout 120 "$TS" run d.yaml --executor slurm >both1.txt 2>&1 &
runner=$!
W=$TRISHIFT_STORE/work/$(key slow d.yaml)/scratch/state
wait_for 60 state_at_least "$W" 2
timeout 120 "$TS" run d.yaml >both2.txt 2>&1
rc2=$?
wait $runner
rc1=$?
check "slurm and local runners on one store both succeed" test "$rc1-$rc2" = "0-0"
check "... and the step ran once" test "$(grep -c '^start' "$TSLOW_LOG")" = 1
check "... the local one waited for the key" contains both2.txt "waiting: another runner is building key"
unset TSLOW_LOG

# a sharded step: its shares go to Slurm as one job array; the merge equals the local unsharded fit
write_sharded_pipeline sh.yaml 3
write_sharded_pipeline un.yaml ""
K=$(key fit sh.yaml)
TRISHIFT_STORE=$T/local "$TS" run un.yaml >un.txt 2>&1
timeout 300 "$TS" run sh.yaml --executor slurm >sh.txt 2>&1
check "slurm: a sharded pipeline runs" test $? = 0
check "slurm: ... its merge equals the local unsharded fit byte for byte" diff -r "$T/local/store/$K/triplanes" "$TRISHIFT_STORE/store/$K/triplanes"
arrays=$(sqlite3 "$TRISHIFT_STORE/provenance.db" "SELECT group_concat(j.job_id, ' ') FROM step_jobs j JOIN steps s ON s.id=j.step_id WHERE s.run_id=$(last_run) AND s.name LIKE 'fit#_'")
prefixes=$(tr ' ' '\n' <<<"$arrays" | grep -E '^[0-9]+_[0-2]$' | cut -d_ -f1 | sort -u | wc -l)
tasks=$(tr ' ' '\n' <<<"$arrays" | cut -d_ -f2 | sort | tr '\n' ' ')
check "slurm: ... the three shares were one job array (ids ARRAY_0, ARRAY_1, ARRAY_2: $arrays)" test "$prefixes-$tasks" = "1-0 1 2 "
check "slurm: ... the runner said so" contains sh.txt "job array ts-$K-x3"

# kill -9 of the runner while a sharded step's job array runs: the next run
# adopts every task (running or still pending), none runs twice. The shares
# hold at a barrier until the test has seen the adoptions.
cat >a.yaml <<'YAML'
pipeline: slowarray
steps:
  slow: {stage: tslow, params: {steps: 4, label: array}, shards: 3}
YAML
export TSLOW_LOG=$T/tslow-array.log TSLOW_HOLD=$T/array-go
AK=$(key slow a.yaml)
array_tasks() { [ "$(timeout 10 squeue -h -r -n "ts-$AK-x3" -o %i 2>/dev/null | grep -c _)" -ge 3 ]; }
started() { [ -f "$TSLOW_LOG" ] && [ "$(grep -c '^start' "$TSLOW_LOG")" -ge "$1" ]; }
adoptions() { [ "$(grep -c 'adopted slurm job' arr2.txt 2>/dev/null)" -ge 3 ]; }
"$TS" run a.yaml --executor slurm >arr1.txt 2>&1 &
runner=$!
wait_for 60 array_tasks && wait_for 60 started 1
check "slurm: a sharded step's three tasks are queued and one runs" eval 'array_tasks && started 1'
kill -9 $runner
wait $runner 2>/dev/null
timeout 120 "$TS" run a.yaml --executor slurm >arr2.txt 2>&1 &
runner=$!
wait_for 60 adoptions
adopted=$(grep -c 'adopted slurm job' arr2.txt)
touch "$TSLOW_HOLD"
wait $runner
rc=$?
check "slurm: after kill -9 of the runner mid-array the next run adopts all three tasks ($adopted) and exits 0" test "$rc-$adopted" = "0-3"
check "slurm: ... each share ran once, never resumed or restarted" test "$(grep -c '^start' "$TSLOW_LOG")-$(grep -c '^resume' "$TSLOW_LOG")" = "3-0"
check "slurm: ... and the merge holds the three shares in order" eval \
    '[ "$(grep -o "share=[0-9]/3" "$TRISHIFT_STORE/store/$AK/out" | tr "\n" " ")" = "share=0/3 share=1/3 share=2/3 " ]'
unset TSLOW_LOG TSLOW_HOLD

# resources reach sbatch; bad ones are refused at check
cat >r.yaml <<'YAML'
pipeline: res
steps:
  chairs: {stage: synth, params: {kind: armchair, count: 2, seed: 9}, resources: {cpus: 1, mem: 200M, time: 10m}}
YAML
"$TS" check r.yaml >rcheck.txt 2>&1
check "check prints a step's resources" contains rcheck.txt "resources cpus=1 mem=200M time=0-00:10:00 gpus=0"
timeout 120 "$TS" run r.yaml --executor slurm --slurm-opt comment=trishift-test >res.txt 2>&1
check "slurm: a step with resources runs" test $? = 0
S=$TRISHIFT_STORE/store/$(key chairs r.yaml)/log.txt
job=$(sqlite3 "$TRISHIFT_STORE/provenance.db" "SELECT job_id FROM step_jobs WHERE executor='slurm' ORDER BY rowid DESC LIMIT 1")
info=$(timeout 10 scontrol -o show job "$job")
check "slurm: ... with the cpus, memory, time limit and extra option asked for" eval 'grep -q "NumCPUs=1" <<<"$info" && grep -q "MinMemoryNode=200M" <<<"$info" && grep -q "TimeLimit=00:10:00" <<<"$info" && grep -q "Comment=trishift-test" <<<"$info"'
sed 's/mem: 200M/mem: lots/' r.yaml >rbad.yaml
"$TS" check rbad.yaml >/dev/null 2>rbad.txt
rc=$?
check "a bad resources.mem: exit 2 naming it" eval 'test $rc = 2 && contains rbad.txt "rbad.yaml:3:" && contains rbad.txt "resources.mem"'
SLURM_CONF=$T/none.conf "$TS" run p.yaml --executor slurm --force count >noctl.txt 2>&1
rc=$?
check "--executor slurm without a reachable controller: exit 2 with a message" eval 'test $rc = 2 && contains noctl.txt "no Slurm controller is reachable"'
