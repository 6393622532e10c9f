#!/bin/bash
# Issue 16 ablation on the cube: what each part of profiles/demo-recipe.toml buys on bench-shifted.
#   A  no randomisation      (one fixed bench-paper scene while collecting; no augmentation; plain input)
#   B  randomised collection (a new scene per segment; no augmentation; plain input)
#   C  B + augmentation
#   D  C + per-image input normalisation = the recipe (the demo's run: pass its folder as DEMO_RUN)
# Same sizes (cone 6000, planar 2000), same training recipe otherwise; B and C train on D's datasets.
# Then 50 trials each on bench-shifted with batch seed 777 (no choice was made on it).
#   bash bench/ablation_recipe.sh DEMO_RUN [OUT (default /tmp/ablation)]
set -e
cd "$(dirname "$0")/.."
export MUJOCO_GL=egl
D=${1:?the folder of a cube demo run (python -m app demo --object cube --out DIR)}; R=${2:-/tmp/ablation}
PY=.venv/bin/python
rm -rf $R; mkdir -p $R
profile() {  # name, extra TOML tables over demo-recipe
  printf 'extends = "demo-recipe"\nname = "ablation-%s"\n%b\n' "$1" "$2" > $R/$1.toml
}
PLAIN='[train]\ninput_norm = "dataset"\naugment_hue_deg = 0.0\naugment_gamma = 0.0\naugment_blur_sigma_px = 0.0\naugment_noise_std = 0.0\naugment_jpeg_quality = 0\naugment_erase_p = 0.0'
AUG='[train]\ninput_norm = "dataset"'
profile A "[randomize]\nper = \"off\"\n$PLAIN"
profile B "$PLAIN"
profile C "$AUG"
$PY -m app teach --profile bench-paper --object cube --from-object --data-root $R/data --json | tail -1
for fam in cone planar; do
  $PY -m app collect --profile $R/A.toml --object cube --family $fam --data-root $R/data --out $R/A/ds/$fam --json | tail -1
done
date
for v in A B C; do
  for fam in cone planar; do
    ds=$R/A/ds/$fam; [ $v = A ] || ds=$D/datasets/cube/$fam
    $PY -m app train --profile $R/$v.toml --dataset $ds --object cube --family $fam --models-root $R/$v/models --json | tail -1 > $R/$v-train-$fam.json
  done
  date
done
mkdir -p $R/D/models/cube && cp -r $D/models/cube/* $R/D/models/cube/ 2>/dev/null || cp -r $D/models/* $R/D/models/
for v in A B C D; do
  $PY -m app trials --profile bench-shifted --object cube --n 50 --seed 777 --data-root $R/data --models-root $R/$v/models --log $R/$v-trials.jsonl --json | tail -1 > $R/$v-trials.json
done
date
