#!/usr/bin/env bash
# The one test entry (make test): runs every test program and script, each of
# which prints "PASS name" / "FAIL name: why" lines, and ends with the line
# "N passed, N failed". Exits non-zero on any failure.
set -u
cd "$(dirname "$0")/.."
BIN=${BIN:-bin}
BUILD=${BUILD:-build/rel}
export BIN BUILD
passed=0
failed=0

# counts and shows one finished test: its name, exit status, output and seconds
report() {
    local name=$1 rc=$2 out=$3 secs=$4 p f
    p=$(grep -c '^PASS ' <<<"$out")
    f=$(grep -c '^FAIL ' <<<"$out")
    # anything but PASS lines is shown: failures and what they printed
    grep -v '^PASS ' <<<"$out" | grep -v '^# [0-9]* passed' | sed 's/^/    /'
    if [ "$rc" -ne 0 ] && [ "$f" -eq 0 ]; then
        echo "FAIL $name: exited $rc without reporting a failure"
        f=1
    fi
    # a C test program ends with its "# N passed, M failed" line (TEST_END):
    # one that returned early reports fewer passes and must not look green
    if [ "${name#test_}" != "$name" ] && [ -x "$BUILD/tests/$name" ] && ! grep -q '^# [0-9]* passed, [0-9]* failed$' <<<"$out"; then
        echo "FAIL $name: ended without its summary line (it stopped early)"
        f=$((f + 1))
    fi
    printf '%-28s %4d passed, %d failed (%ds)\n' "$name" "$p" "$f" "$secs"
    passed=$((passed + p))
    failed=$((failed + f))
}

run_one() {
    local name=$1 start=$SECONDS out rc
    shift
    out=$("$@" 2>&1)
    rc=$?
    report "$name" "$rc" "$out" $((SECONDS - start))
}

# The Slurm test spends four fifths of its time waiting on its one-node
# cluster's scheduler, so it runs beside the others (and is reported last).
bg=$(mktemp -d)
(s=$(date +%s); bash tests/runner/test_slurm.sh >"$bg/out" 2>&1; echo $? >"$bg/rc"; echo $(($(date +%s) - s)) >"$bg/secs") &
bg_pid=$!

for t in "$BUILD"/tests/test_*; do
    [ -x "$t" ] && run_one "$(basename "$t")" "$t"
done
for t in tests/runner/test_*.sh; do
    [ "$t" = tests/runner/test_slurm.sh ] && continue
    run_one "$(basename "$t" .sh)" bash "$t"
done

wait "$bg_pid"
report test_slurm "$(cat "$bg/rc" 2>/dev/null || echo 1)" "$(cat "$bg/out")" "$(cat "$bg/secs" 2>/dev/null || echo 0)"
rm -rf "$bg"

echo "$passed passed, $failed failed"
[ "$failed" -eq 0 ]
