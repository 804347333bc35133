#!/usr/bin/env bash
# Every param a stage's code asks for (stage_int/str/float/bool/ints with a
# literal name, in its folder and in the shared functions it calls that read
# params) is in its schema: a misspelt name fails here, on every code path,
# not only when a test happens to run that path (at run time it aborts).
. "$(dirname "$0")/lib.sh"
cd "$ROOT"
asked() { grep -hoE 'stage_(int|str|float|bool|ints)\([A-Za-z_>.-]+, "[a-z_0-9]+"' "$@" 2>/dev/null | sed -E 's/.*"([a-z_0-9]+)"/\1/' | sort -u; }
# the names under params: in a stage schema (two-space keys of that section)
declared() { awk '/^params:/ { on = 1; next } /^[a-z]/ { on = 0 } on && /^  [a-z_0-9]+:/ { sub(/^  /, ""); sub(/:.*/, ""); print }' "$1" | sort -u; }
total=0
for dir in stages/*/; do
    st=$(basename "$dir")
    [ "$st" = lib ] && continue
    schema=schemas/stages/$st.yaml
    files=("$dir"*.c)
    # shared functions that read params for the stage that calls them
    grep -qE 'modelcfg_from_stage\(' "$dir"*.c && files+=(stages/lib/nn/modelcfg.c)
    grep -qE 'trainloop_from_stage\(' "$dir"*.c && files+=(stages/lib/nn/trainloop.c)
    missing=$(comm -23 <(asked "${files[@]}") <(declared "$schema") | tr '\n' ' ')
    n=$(asked "${files[@]}" | wc -l)
    total=$((total + n))
    check "$st: the $n params its code asks for are all in $schema" test -z "$missing"
    [ -z "$missing" ] || echo "   not in the schema: $missing"
done
check "the check saw the stages' params ($total names)" test "$total" -gt 100

# Each stage binds its params once: one function of its folder reads them
# (bind_params, or fit's fit_cfg_from), and the rest of its code takes the
# typed struct, not the stage context.
readers() { awk '/^[a-z].*\(/ && !/;$/ { name = $0; sub(/\(.*/, "", name); sub(/.* \**/, "", name) } /stage_(int|str|float|bool|ints)\(/ { print name }' "$@" | sort -u; }
for dir in stages/*/; do
    st=$(basename "$dir")
    [ "$st" = lib ] && continue
    r=$(readers "$dir"*.c | tr '\n' ' ')
    check "$st: its params are read in one function ($r)" test "$(readers "$dir"*.c | wc -l)" -le 1
done
