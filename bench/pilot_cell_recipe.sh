#!/bin/bash
# Issue 16 pilot: profiles/demo-recipe.toml (the demo's recipe) for one object (teach, collect cone + planar, train both), then
# 50 trials each on bench-paper and bench-shifted, vision and the blind baseline.
#   bash bench/pilot_cell_recipe.sh [OUT (default /tmp/pilot)] [OBJECT (default cube)]
set -e
cd "$(dirname "$0")/.."
export MUJOCO_GL=egl
R=${1:-/tmp/pilot}; OBJ=${2:-cube}; rm -rf $R; mkdir -p $R/trials
PY=.venv/bin/python
date
$PY -m app teach --profile demo-recipe --object $OBJ --from-object --data-root $R/data --json | tail -1
$PY -m app collect --profile demo-recipe --object $OBJ --family cone --data-root $R/data --out $R/ds/cone --json | tail -1
$PY -m app collect --profile demo-recipe --object $OBJ --family planar --data-root $R/data --out $R/ds/planar --json | tail -1
date
$PY -m app train --profile demo-recipe --dataset $R/ds/cone --object $OBJ --family cone --models-root $R/models --json | tail -1
date
$PY -m app train --profile demo-recipe --dataset $R/ds/planar --object $OBJ --family planar --models-root $R/models --json | tail -1
date
for prof in bench-paper bench-shifted; do
  for mode in "" "--blind"; do
    $PY -m app trials --profile $prof --object $OBJ --n 50 $mode --data-root $R/data --models-root $R/models --log $R/trials/$prof${mode}.jsonl --json | tail -1
  done
done
date
