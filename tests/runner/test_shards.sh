#!/usr/bin/env bash
# Sharded steps (shards: N): the head, shares and merge a step becomes, the
# merge's key and bytes equal to the unsharded step's, a stored merge that
# leaves its shares nothing to do, a killed share resumed, refused misuse.
. "$(dirname "$0")/lib.sh"
cd "$T"
write_sharded_pipeline s.yaml 3
write_sharded_pipeline u.yaml ""
"$TS" check s.yaml >check.txt 2>&1
rc=$?
check "check accepts a sharded step" test $rc = 0
for s in 'fit#head' 'fit#0' 'fit#1' 'fit#2'; do
    check "check lists the step $s" contains check.txt "step $s "
done
check "check shows the merge's inputs: the head and the shares in order" eval 'contains check.txt "shard-head:triplanes <- fit#head.triplanes" && contains check.txt "shard-part:triplanes[2] <- fit#2.triplanes"'
check "the merge has the unsharded step's key" test "$(key fit s.yaml)" = "$(key fit u.yaml)"
n=$( (key 'fit#head' s.yaml; key 'fit#0' s.yaml; key 'fit#1' s.yaml; key 'fit#2' s.yaml; key fit s.yaml) | sort -u | wc -l)
check "... five distinct keys" test "$n" = 5
check "--set reaches the shares too" test "$(key 'fit#0' s.yaml --set fit.steps_b=41)" != "$(key 'fit#0' s.yaml)"

"$TS" run s.yaml >run1.txt 2>&1
rc=$?
check "the sharded pipeline runs" test $rc = 0
check "stage summaries name the published store path, not the work folder" eval 'grep -q "^\[fit\] fit: .* in $TRISHIFT_STORE/store/" run1.txt && ! grep -q "/work/.*/out" run1.txt'
check "... the shares ran" eval 'test "$(grep -c "^\[fit#[0-2]\] done in" run1.txt)" = 3'
K=$(key fit s.yaml)
TRISHIFT_STORE=$T/plain "$TS" run u.yaml >plain.txt 2>&1
rc=$?
check "the unsharded pipeline runs (another store)" test $rc = 0
check "the merged triplanes equal the unsharded fit's byte for byte" diff -r "$TRISHIFT_STORE/store/$K/triplanes" "$T/plain/store/$K/triplanes"
for so in wt:meshes samp:samples; do
    s=${so%:*} o=${so#*:}
    k=$(key $s s.yaml)
    A=$TRISHIFT_STORE/store/$k/$o B=$T/plain/store/$k/$o
    check "the merged $s has the unsharded key" test "$k" = "$(key $s u.yaml)"
    check "the merged $s equals the unsharded one byte for byte, its tables included ($(ls "$B" | wc -l) entries)" diff -r "$A" "$B"
done

"$TS" run s.yaml >run2.txt 2>&1
check "a second run is cached, the shares included" eval 'contains run2.txt "0 ran, 0 resumed" && contains run2.txt "[fit#1] cached   (its merge fit is stored)"'
"$TS" run u.yaml >run3.txt 2>&1
check "the unsharded step finds the sharded run's output (one key)" contains run3.txt "[fit] cached"

# a share killed after its first shape: the next run resumes it; bytes unchanged
export TRISHIFT_STORE=$T/kill
TS_KILL_AT=fit.stage_b.shape:1 "$TS" run s.yaml >kill1.txt 2>&1
rc=$?
check "a share killed in stage B fails the run" eval 'test $rc != 0 && contains kill1.txt "killed by signal 9"'
"$TS" run s.yaml >kill2.txt 2>&1
rc=$?
check "the next run resumes the killed share" eval 'test $rc = 0 && grep -q "^\[fit#[0-2]\] resuming" kill2.txt'
check "... and the merge still equals the unsharded fit" diff -r "$TRISHIFT_STORE/store/$K/triplanes" "$T/plain/store/$K/triplanes"

# refused: a stage that cannot be sharded, a count out of range
cat >bad.yaml <<'YAML'
pipeline: bad
steps:
  chairs: {stage: synth, params: {kind: armchair, count: 2}}
  count: {stage: tcount, in: {meshes: chairs.meshes}, shards: 2}
YAML
"$TS" check bad.yaml >bad.txt 2>&1
rc=$?
check "shards on a stage that cannot be sharded: exit 2, named" eval 'test $rc = 2 && contains bad.txt "bad.yaml:4:" && contains bad.txt "stage tcount cannot be sharded"'
write_sharded_pipeline z.yaml 0
"$TS" check z.yaml >z.txt 2>&1
rc=$?
check "shards: 0 is refused: exit 2" eval 'test $rc = 2 && contains z.txt "shards: expected an integer from 1 to 1024"'
