#!/usr/bin/env bash
# Every file of the bad-pipeline corpus is refused by `check` and by `run`
# with exit 2 and a message naming file:line:column; nothing is run or stored.
. "$(dirname "$0")/lib.sh"
cd "$ROOT"
for f in tests/data/bad-pipelines/*.yaml; do
    exp=$(head -1 "$f" | sed 's/^# expect: //')
    pos=${exp%% *}
    txt=${exp#* }
    "$TS" check "$f" >"$T/out" 2>"$T/err"
    rc=$?
    want=$txt
    [ "$pos" != "-" ] && want="$f:$pos"
    check "bad pipeline $(basename "$f" .yaml): exit 2" test "$rc" = 2
    check "bad pipeline $(basename "$f" .yaml): message" eval 'contains "$T/err" "$want" && contains "$T/err" "$txt"'
done

# binary garbage, a NUL in the middle, and a file too large to be a pipeline
printf '\x7fELF\x02\x01\x01\x00\x00\x00\x00\x00\x00\x00\x00\x00\x03\x00\x3e\x00\xfe\xff' >"$T/garbage.yaml"
"$TS" check "$T/garbage.yaml" 2>"$T/err"
check "binary garbage: exit 2" test $? = 2
check "binary garbage: message" contains "$T/err" "not a text file"
printf 'pipeline: t\nsteps:\n  a: {stage: "syn\0th"}\n' >"$T/nul.yaml"
"$TS" check "$T/nul.yaml" 2>"$T/err"
check "NUL inside a value: exit 2" test $? = 2
head -c 5000000 /dev/zero | tr '\0' '#' >"$T/big.yaml"
"$TS" check "$T/big.yaml" 2>"$T/err"
check "oversized file: exit 2" test $? = 2
check "oversized file: message" contains "$T/err" "larger than"
"$TS" check "$T/nonexistent.yaml" 2>"$T/err"
check "missing file: exit 2" test $? = 2
check "missing file: message names it" contains "$T/err" "nonexistent.yaml: cannot open"

# run refuses the same way, before creating anything
"$TS" run tests/data/bad-pipelines/cycle.yaml 2>"$T/err"
check "run refuses a cycle with exit 2" test $? = 2
check "run of a bad pipeline stores nothing" test ! -e "$TRISHIFT_STORE"

# bad --set overrides name what is wrong
write_pipeline "$T/p.yaml"
"$TS" check "$T/p.yaml" --set chairs.count=-1 2>"$T/err"
check "--set out of range: exit 2" test $? = 2
check "--set out of range: message" contains "$T/err" "--set chairs.count=-1: step chairs: param count: -1 is below the minimum 1"
"$TS" check "$T/p.yaml" --set chair.count=5 2>"$T/err"
check "--set unknown step" contains "$T/err" "the pipeline has no step 'chair'"
"$TS" check "$T/p.yaml" --set chairs.cnt=5 2>"$T/err"
check "--set unknown param" contains "$T/err" "stage synth has no param 'cnt'"
"$TS" check "$T/p.yaml" --set m=5 2>"$T/err"
check "--set unknown var" contains "$T/err" "the pipeline has no var 'm' (vars: n, seed)"
"$TS" frobnicate 2>"$T/err"
check "unknown command: exit 2" test $? = 2
"$TS" run 2>"$T/err"
check "run without a file: exit 2" test $? = 2
