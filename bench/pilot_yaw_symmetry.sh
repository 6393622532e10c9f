#!/bin/bash
# Issue 16: the rotation families at +-45 deg with the yaw head modulo the object's symmetry
# ([train] yaw_symmetry_deg, the cube's 90 deg). The demo's --yaw recipe (profiles/demo-recipe-yaw.toml)
# with the collection's yaw range widened to +-45 deg, the default preset's 4,000 / 5,700 samples, then
# 50 trials each on bench-paper at +-45 deg (batch seed 777, held out), vision and the blind baseline.
#   bash bench/pilot_yaw_symmetry.sh [OUT (default /tmp/pilot_yaw)] [OBJECT (default cube)] [SYMMETRY_DEG (default 90)]
set -e
cd "$(dirname "$0")/.."
export MUJOCO_GL=egl
R=${1:-/tmp/pilot_yaw}; OBJ=${2:-cube}; SYM=${3:-90}; rm -rf $R; mkdir -p $R/trials
PY=.venv/bin/python
cat > $R/recipe.toml <<TOML
extends = "demo-recipe-yaw"
name = "pilot-yaw-symmetry"
description = "the demo's --yaw recipe over +-45 deg, the yaw head modulo the object's symmetry"
[collect]
twin_transit = "teleport"
[collect.planar_rot]
samples = 4000
yaw_range_deg = 45.0
[collect.cone_rot]
samples = 5700
yaw_range_deg = 45.0
[train]
yaw_symmetry_deg = $SYM
TOML
date
$PY -m app teach --profile $R/recipe.toml --object $OBJ --from-object --data-root $R/data --json | tail -1
$PY -m app collect --profile $R/recipe.toml --object $OBJ --family cone-rot --data-root $R/data --out $R/ds/cone-rot --json | tail -1
$PY -m app collect --profile $R/recipe.toml --object $OBJ --family planar-rot --data-root $R/data --out $R/ds/planar-rot --json | tail -1
date
# the two trainings side by side (each uses one torch thread)
$PY -m app train --profile $R/recipe.toml --dataset $R/ds/cone-rot --object $OBJ --family cone-rot --models-root $R/models --json > $R/train_cone_rot.json 2> $R/train_cone_rot.log &
$PY -m app train --profile $R/recipe.toml --dataset $R/ds/planar-rot --object $OBJ --family planar-rot --models-root $R/models --json > $R/train_planar_rot.json 2> $R/train_planar_rot.log
wait
tail -c 600 $R/train_cone_rot.json; tail -c 600 $R/train_planar_rot.json
date
for mode in "" "--blind"; do
  $PY -m app trials --profile bench-paper --object $OBJ --n 50 --yaw-range 45 --seed 777 $mode \
    --coarse-family cone-rot --refine-family planar-rot --data-root $R/data --models-root $R/models \
    --log $R/trials/bench-paper-yaw45${mode}.jsonl --json | tail -1
done
date
