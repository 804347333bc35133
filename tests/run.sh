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

run_one() {
    local name=$1
    shift
    local start=$SECONDS out rc p f
    out=$("$@" 2>&1)
    rc=$?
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
    printf '%-28s %4d passed, %d failed (%ds)\n' "$name" "$p" "$f" $((SECONDS - start))
    passed=$((passed + p))
    failed=$((failed + f))
}

for t in "$BUILD"/tests/test_*; do
    [ -x "$t" ] && run_one "$(basename "$t")" "$t"
done
for t in tests/runner/test_*.sh; do
    run_one "$(basename "$t" .sh)" bash "$t"
done

echo "$passed passed, $failed failed"
[ "$failed" -eq 0 ]
