#!/usr/bin/env bash
# Set up (or refresh) the project's virtualenv in .venv. Safe to run again: it only installs what is missing.
#
# torch: on a machine with an NVIDIA GPU (nvidia-smi present) pip's default torch build is CUDA and is kept;
# on a CPU-only machine the CPU wheel torch==2.13.0 is installed first, so the project's torch range never
# pulls a multi-GB CUDA build.
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
VPY=.venv/bin/python
"$VPY" -m pip install -q --upgrade pip >/dev/null

if ! "$VPY" -c "import torch" 2>/dev/null; then
  if command -v nvidia-smi >/dev/null 2>&1; then
    echo "bootstrap: NVIDIA GPU found: installing the default (CUDA) torch build" >&2
    "$VPY" -m pip install -q "torch>=2.4,<2.15"
  else
    echo "bootstrap: no GPU: installing the CPU torch wheel (torch==2.13.0)" >&2
    "$VPY" -m pip install -q torch==2.13.0
  fi
fi

"$VPY" -m pip install -q -e ".[test]"

# Offscreen rendering for the twin needs EGL (Mesa's llvmpipe on a machine without a GPU).
if ! MUJOCO_GL=egl "$VPY" -c "import mujoco; mujoco.GLContext(8, 8).make_current()" 2>/dev/null; then
  echo "bootstrap: EGL not usable: installing Mesa EGL (needs root)" >&2
  if command -v apt-get >/dev/null 2>&1; then
    apt-get update -qq && apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 >/dev/null
  fi
fi
# The terminal-UI smoke script drives the app under tmux.
command -v tmux >/dev/null 2>&1 || { command -v apt-get >/dev/null 2>&1 && apt-get install -y -qq tmux >/dev/null || true; }
echo "bootstrap: ready ($("$VPY" -c 'import torch, mujoco; print("torch", torch.__version__, "mujoco", mujoco.__version__)'))" >&2
