#!/usr/bin/env bash
# make bench [BENCH=prefix]: one line per comparison,
#   bench <name> ours=<v><unit> peer=<peer> peer_value=<v><unit> speedup=<peer/ours>
set -u
cd "$(dirname "$0")/.."
BUILD=${BUILD:-build/rel}
for b in "$BUILD"/bench/bench_*; do
    [ -x "$b" ] && "$b" "${1:-}"
done
