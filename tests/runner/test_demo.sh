#!/usr/bin/env bash
# The demo pipeline end to end at a tiny size: every stage from synth to the
# report runs under the runner, the report's tables have numbers and name the
# steps and keys that made them, and a second run is all cached.
. "$(dirname "$0")/lib.sh"
cd "$ROOT"
TINY=(--set count=4 --set test=0.5 --set points=3000 --set voxel=0.03125 --set subset=4 --set fit_a=60 --set fit_b=30
      --set train_steps=12 --set train_samples=2 --set cls_steps=12 --set cls_more=2 --set cls_points=3000 --set judge_steps=30 --set judge_points=128 --set N=12 --set S=6
      --set mesh_res=32 --set eval_points=256)
RETRY=(--set N_retry=12 --set S_retry=6) # the demo's retry pass (apply.yaml has none)
"$TS" run pipelines/demo.yaml "${TINY[@]}" "${RETRY[@]}" --threads 2 >"$T/run1.txt" 2>&1
rc=$?
check "the tiny demo runs end to end (exit 0)" test $rc = 0
[ $rc = 0 ] || tail -30 "$T/run1.txt"
R=$(awk -F'\t' '$1 == "report.report" { print $2 }' "$T/run1.txt")
check "the runner prints where the report is" test -n "$R" -a -f "$R/report.html"
check "the report has Table 1 and Table 2" eval 'contains "$R/report.md" "Table 1: one-sided Chamfer distance" && contains "$R/report.md" "Table 2: MMD-CD"'
check "the report has a row per method and baseline" eval 'for m in identity reconstruction full no_cls no_spg sdedit retrieval; do contains "$R/report.md" "| $m |" || exit 1; done'
check "the report has the pictures" test -f "$R/images/1-grid-1.png"
# the last two fields of a cell's line are its step and key (titles hold commas)
line=$(grep -F ',"full",cd_input,' "$R/report.csv" | head -1)
key=$(awk -F, '{ print $NF }' <<<"$line")
step=$(awk -F, '{ print $(NF-1) }' <<<"$line")
check "a report cell names the step that made it" test "$step" = '"evaluate@full"'
check "... and its key, which is that step's store entry" test -n "$key" -a -d "$TRISHIFT_STORE/store/$key/evaluation"
"$TS" run pipelines/demo.yaml "${TINY[@]}" "${RETRY[@]}" --threads 2 >"$T/run2.txt" 2>&1
check "the report has the generation row (the target model's samples, meshed and scored)" eval 'contains "$R/report.md" "| generation (samples) |"'
check "a second run of the demo is all cached" eval 'contains "$T/run2.txt" " 0 ran, 0 resumed, 55 cached, 0 failed"'
# pipelines/apply.yaml: the demo's models on a folder of the user's meshes, nothing retrained
mkdir -p "$T/mine"
cp "$ROOT/tests/data/real-furniture/armchair-001.obj" "$ROOT/tests/data/real-furniture/armchair-086.obj" "$T/mine/"
"$TS" run pipelines/apply.yaml "${TINY[@]}" --set meshes="$T/mine" --threads 2 >"$T/apply.txt" 2>&1
rc=$?
check "apply.yaml translates a folder of the user's meshes (exit 0)" test $rc = 0
[ $rc = 0 ] || tail -20 "$T/apply.txt"
check "... with every trained step from the demo's store (19 cached, none trained)" eval 'for s in armchairs armless tight_armchairs tight_armless samples_armchairs samples_armless triplanes_chairs planes_chairs diffusion_armless more_armchairs more_armless tight_more_armchairs tight_more_armless samples_more_armchairs samples_more_armless triplanes_more planes_more classifier_chairs judge; do grep -qF "[$s] cached" "$T/apply.txt" || { echo "  $s not cached"; exit 1; }; done'
check "... running only the user's 10 steps" contains "$T/apply.txt" " 10 ran, 0 resumed, 19 cached, 0 failed"
E=$(awk -F'\t' '$1 == "evaluate_user.evaluation" { print $2 }' "$T/apply.txt")
P=$(awk -F'\t' '$1 == "pictures_user.images" { print $2 }' "$T/apply.txt")
check "... an evaluation of both meshes and the input | translation pictures" eval 'test "$(($(wc -l <"$E/per_shape.tsv") - 1))" = 2 && test -f "$P/grid.png"'
# The store's promise: the same inputs at the same thread count publish the same bytes.
# A second store, the same tiny demo: every step's output folder (not its log or metrics) byte for byte.
TRISHIFT_STORE=$T/again "$TS" run pipelines/demo.yaml "${TINY[@]}" "${RETRY[@]}" --threads 2 >"$T/run3.txt" 2>&1
check "the tiny demo runs again into a second store" eval 'contains "$T/run3.txt" " 55 ran, 0 resumed, 0 cached, 0 failed"'
n=0 differ=""
demo_keys=$(grep -oE 'store/[0-9a-f]{64}' "$T/run3.txt" | sed 's|store/||' | sort -u)
for k in $demo_keys; do
    e=$TRISHIFT_STORE/store/$k/
    [ -f "$e/MANIFEST" ] || continue
    for o in "$e"*/; do
        o=$(basename "$o")
        n=$((n + 1))
        diff -rq "$e$o" "$T/again/store/$k/$o" >/dev/null 2>&1 || differ="$differ $k/$o:$(diff -rq "$e$o" "$T/again/store/$k/$o" 2>&1 | head -3 | tr '\n' ' ')"
    done
done
check "every one of the 55 steps' outputs ($n folders) is byte-identical in both stores, tables and models included" eval 'test -z "$differ" -a $n -ge 55'
[ -z "$differ" ] || echo "    differ:$differ"
