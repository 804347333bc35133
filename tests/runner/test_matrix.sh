#!/usr/bin/env bash
# List inputs and step matrices: expansion, names, keys, references to
# instances, the order of a list, --set/--only/--force on a matrix.
. "$(dirname "$0")/lib.sh"
cd "$T"
cat >m.yaml <<'YAML'
pipeline: matrix
vars: {n: 4}
steps:
  chairs: {stage: synth, params: {kind: armchair, count: "${n}", seed: 3}}
  count:
    stage: tcount
    matrix: {mult: [1, 2, 3]}
    in: {meshes: chairs.meshes}
    params: {mult: "${matrix.mult}"}
  plain2:
    stage: tcount
    in: {meshes: chairs.meshes}
    params: {mult: 2}
  pair:
    stage: tcount
    matrix: {mult: [1, 2], note: [a, b.5]}
    in: {meshes: chairs.meshes}
    params: {mult: "${matrix.mult}", note: "${matrix.note}"}
  merged:
    stage: tmerge
    in: {parts: [count@3.summary, count@1.summary, plain2.summary]}
  every:
    stage: tmerge
    in: {parts: [count@*.summary], extra: pair@2-b.5.summary}
  follow:
    stage: tmerge
    matrix: {m: [1, 3]}
    in: {parts: "count@${matrix.m}.summary"}
  pairs:
    stage: tcount
    matrix: {dir: [{name: ab, m: 2, note: x}, {m: 3, note: y}]}
    in: {meshes: chairs.meshes}
    params: {mult: "${matrix.dir.m}", note: "${matrix.dir.note}"}
YAML
"$TS" check m.yaml >check.txt 2>err.txt
check "check accepts a matrix pipeline" test $? = 0
check "check prints the expansion" contains check.txt "matrix count over mult: 3 steps count@1, count@2, count@3"
check "check prints a two-key expansion in order" contains check.txt "matrix pair over mult x note: 4 steps pair@1-a, pair@1-b.5, pair@2-a, pair@2-b.5"
check "an instance has its own key" test "$(key count@1 m.yaml)" != "$(key count@2 m.yaml)"
check "an instance's key is the plain step's with the same params" test "$(key count@2 m.yaml)" = "$(key plain2 m.yaml)"
check "mapping items: named by their name field, else their fields joined" contains check.txt "matrix pairs over dir: 2 steps pairs@ab, pairs@3-y"
check "a list input in the printed graph" contains check.txt "in  parts        <- count@1.summary"

"$TS" run m.yaml >run.txt 2>&1
check "run of a matrix pipeline exits 0" test $? = 0
out() { cat "$TRISHIFT_STORE/store/$(key "$1" m.yaml)/summary" | tr '\n' ' '; }
check "each instance ran with its value" test "$(out count@1)$(out count@2)$(out count@3)" = "4 8 12 "
check "a list input arrives in the order written" test "$(out merged)" = "12 4 8 "
check "STEP@* is every instance, in expansion order" test "$(out every)" = "4 8 12 "
check "a matrix step refers to another's instance" test "$(out follow@3)" = "12 "
check "\${matrix.KEY.FIELD} reads a mapping item's field" test "$(out pairs@ab)$(out pairs@3-y)" = "8 12 "
n=$(sqlite3 "$TRISHIFT_STORE/provenance.db" "SELECT count(*) FROM steps WHERE run_id=$(last_run) AND status='ran' AND name IN ('count@2','plain2')")
check "count@2 and plain2 share one cache entry (one ran)" test "$n" = 1
slots=$(sqlite3 "$TRISHIFT_STORE/provenance.db" "SELECT group_concat(name || '=' || ref, ' ') FROM (SELECT i.name, i.ref FROM step_inputs i JOIN steps s ON s.id=i.step_id WHERE s.name='merged' ORDER BY i.name)")
check "provenance records each list slot" test "$slots" = "parts[0]=count@3.summary parts[1]=count@1.summary parts[2]=plain2.summary"

sed 's/parts: \[count@3.summary, count@1.summary, plain2.summary\]/parts: [count@1.summary, count@3.summary, plain2.summary]/' m.yaml >m2.yaml
check "the order of a list is part of the key" test "$(key merged m.yaml)" != "$(key merged m2.yaml)"
check "--set on one instance changes only it" test "$(key count@1 m.yaml --set count@1.note=x)" != "$(key count@1 m.yaml)" -a "$(key count@2 m.yaml --set count@1.note=x)" = "$(key count@2 m.yaml)"
check "--set on a matrix name changes every instance" test "$(key count@1 m.yaml --set count.note=x)" != "$(key count@1 m.yaml)" -a "$(key count@3 m.yaml --set count.note=x)" != "$(key count@3 m.yaml)"
check "--set on an instance with a '.' in its name" test "$(key pair@2-b.5 m.yaml --set pair@2-b.5.note=y)" != "$(key pair@2-b.5 m.yaml)"

"$TS" run m.yaml --force count >force.txt 2>&1
n=$(sqlite3 "$TRISHIFT_STORE/provenance.db" "SELECT count(*) FROM steps WHERE run_id=$(last_run) AND status='ran' AND name LIKE 'count@%'")
check "--force on a matrix name reruns every instance" test "$n" = 3
rm -rf "$TRISHIFT_STORE"
"$TS" run m.yaml --only follow >only.txt 2>&1
check "--only on a matrix name exits 0" test $? = 0
ran=$(sqlite3 "$TRISHIFT_STORE/provenance.db" "SELECT group_concat(name, ' ') FROM (SELECT name FROM steps WHERE run_id=$(last_run) ORDER BY name)")
check "--only on a matrix name runs its instances and what they need" test "$ran" = "chairs count@1 count@3 follow@1 follow@3"

# a stage run by hand: a list input repeats --in, any other input refuses it
printf '1\n' >a.txt; printf '2\n' >b.txt
bash "$ROOT/tests/runner/stages/trishift-tmerge" --in parts=a.txt --in parts=b.txt --out summary=ab.txt --metrics mm.yaml
check "a stage takes a repeated --in as a list" test "$(tr '\n' ' ' <ab.txt)" = "1 2 "
"$BIN/trishift-normalize" --in triplanes=a --in triplanes=b --out planes=p 2>err.txt
check "a single input given twice: exit 2" test $? = 2
check "a single input given twice: message" contains err.txt "--in triplanes given twice"
