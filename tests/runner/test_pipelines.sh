#!/usr/bin/env bash
# The project's pipelines resolve: demo, quality and tables as they are, shapenet on a
# small fake ShapeNet tree with LOGAN-style split lists.
. "$(dirname "$0")/lib.sh"
cd "$ROOT"
"$TS" check pipelines/demo.yaml >"$T/demo.txt" 2>"$T/err"
check "check pipelines/demo.yaml" test $? = 0
check "demo: the ablation matrix expands" contains "$T/demo.txt" "matrix translate over method: 4 steps translate@full, translate@no_cls, translate@no_spg, translate@sdedit"
check "demo: the report takes every evaluation" contains "$T/demo.txt" "in  evaluations  <- evaluate@sdedit.evaluation"
"$TS" check pipelines/quality.yaml >"$T/quality.txt" 2>"$T/err"
check "check pipelines/quality.yaml" test $? = 0
check "quality: the generation row and the report" contains "$T/quality.txt" "in  evaluations  <- evaluate_generation.evaluation"
"$TS" check pipelines/tables.yaml >"$T/tables.txt" 2>"$T/err"
check "check pipelines/tables.yaml" test $? = 0
check "tables: six directions x four methods" contains "$T/tables.txt" "matrix translate over dir x method: 24 steps"
check "tables: cross-plane and concat models per target domain" contains "$T/tables.txt" "matrix model over dom x mode: 12 steps"
check "tables: the N sweep" contains "$T/tables.txt" "matrix translate_sweep over n x method: 10 steps"

# a fake ShapeNet: two chairs and two tables (v2 layout), split lists per pair
S=$T/shapenet
for m in c1 c2; do mkdir -p "$S/03001627/$m/models"; done
for m in t1 t2; do mkdir -p "$S/04379243/$m/models"; done
for f in "$S"/*/*/models; do
    printf 'v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n' >"$f/model_normalized.obj"
done
L=$T/splits
mkdir -p "$L/arms" "$L/furniture" "$L/tables"
echo c1 >"$L/arms/armchair_train.txt"; echo c2 >"$L/arms/armless_chair_train.txt"
echo c1 >"$L/arms/armchair_test.txt"; echo c2 >"$L/arms/armless_chair_test.txt"
echo c1 >"$L/furniture/chair_train.txt"; echo t1 >"$L/furniture/table_train.txt"
echo c2 >"$L/furniture/chair_test.txt"; echo t2 >"$L/furniture/table_test.txt"
echo t1 >"$L/tables/table_tall_train.txt"; echo t2 >"$L/tables/table_short_train.txt"
SHAPENET_DIR=$S SHAPENET_SPLITS=$L "$TS" check pipelines/shapenet.yaml >"$T/sn.txt" 2>"$T/err"
check "check pipelines/shapenet.yaml on a fake ShapeNet tree" test $? = 0
check "shapenet: imports each domain pair from the split lists" contains "$T/sn.txt" "matrix shapes over pair: 3 steps shapes@arms, shapes@furniture, shapes@tables"
check "shapenet: the paper's triplanes (R 128, C 32)" eval 'contains "$T/sn.txt" "param resolution=128" && contains "$T/sn.txt" "param channels=32"'
SHAPENET_SPLITS=$L "$TS" check pipelines/shapenet.yaml >/dev/null 2>"$T/err"
check "shapenet without SHAPENET_DIR: exit 2" test $? = 2
check "shapenet without SHAPENET_DIR: the message names it" contains "$T/err" "environment variable SHAPENET_DIR is not set"

# --help of a stage reads as documentation: short numbers, visible empty defaults and open ranges, every param described
"$BIN/trishift-fit" --help >"$T/help.txt" 2>&1
check "--help prints ranges in short form ([0, 1], not 0.00050000000000000001)" eval 'grep -q "^  lr  *float  *default 0.001 in \[0, 1\]" "$T/help.txt" && ! grep -q "000000000" "$T/help.txt"'
check "--help shows an open range and an empty default" eval 'grep -q "^  max_rejects .* at least -1" "$T/help.txt" && "$BIN/trishift-train" --help | grep -q "^  domain .*default (empty)"'
undoc=0
for s in synth import watertight sample fit normalize train classify translate extract pointnet evaluate render report; do
    "$BIN/trishift-$s" --help | awk '/^params:/{p=1;next} /^exit codes/{p=0} p' >"$T/p.txt"
    # a param line is followed by its description (or a choices line and then it)
    n=$(awk '/^  [a-z_]+ +[a-z_]+ +default/{if(prev)c++; prev=1; next} {prev=0} END{print c+0}' "$T/p.txt")
    undoc=$((undoc + n))
done
check "every param of every stage has a description in --help" test "$undoc" = 0
