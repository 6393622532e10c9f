#!/usr/bin/env bash
# The operator UI in a real terminal: start `python -m app` (the twin profile) in a detached tmux
# session of 160x50, press a few keys, and print what the screen shows after each step.
#
#   bench/tui_smoke.sh            # uses ./.venv when present, a throw-away data root under /tmp
#
# Steps: wait for the header to show the connected twin, jog +x (x), open the Teach pane (2), save P0 (p),
# start a collection on the Collect pane (F3, n), put the cursor in its seed field (Tab x4) and press the
# stop key there (space: it must stop the collection, not type), show the Logs pane (F6), then quit
# (ctrl+q) and check that the process ended (safe shutdown).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="${PYTHON:-$ROOT/.venv/bin/python}"
[ -x "$PY" ] || PY=python3
SESSION="c2f-tui-smoke-$$"
WORK="$(mktemp -d /tmp/c2f-tui-smoke.XXXXXX)"
trap 'tmux kill-session -t "$SESSION" 2>/dev/null || true; rm -rf "$WORK"' EXIT

capture() {  # the visible screen, without trailing blank lines
  tmux capture-pane -p -t "$SESSION" | sed -e :a -e '/^\s*$/{$d;N;ba' -e '}'
}

wait_for() {  # wait_for TEXT SECONDS: poll the screen until TEXT shows up
  local text="$1" deadline=$((SECONDS + $2))
  while (( SECONDS < deadline )); do
    if capture | grep -qF -- "$text"; then return 0; fi
    sleep 0.5
  done
  echo "timed out waiting for: $text" >&2
  capture >&2
  return 1
}

step() {  # step TITLE: print the screen under a title
  echo
  echo "===== $1 ====="
  capture
}

cd "$ROOT"
tmux new-session -d -s "$SESSION" -x 160 -y 50 \
  "COLORTERM=truecolor MUJOCO_GL=egl $PY -m app tui --data-root $WORK/data --models-root $WORK/models --trials-root $WORK/trials; echo EXITED-\$?; sleep 30"
wait_for "camera ● connected" 60
sleep 1
step "launched: twin, header and Cell pane"
colours=$(tmux capture-pane -e -p -t "$SESSION" | grep -oE '48;(2;[0-9]+;[0-9]+;[0-9]+|5;[0-9]+)' | sort -u | wc -l || true)
echo "distinct background colours on screen (the camera's half blocks draw most of them): $colours"

tmux send-keys -t "$SESSION" x
wait_for "jog x+ done" 30
sleep 0.5
step "after x (jog +x, 5 mm)"

tmux send-keys -t "$SESSION" 2
sleep 1
tmux send-keys -t "$SESSION" p
wait_for "teach done" 20
sleep 1.5
step "Teach pane after p (save P0)"

tmux send-keys -t "$SESSION" F3
sleep 1
tmux send-keys -t "$SESSION" n
wait_for "/s  ETA" 30
tmux send-keys -t "$SESSION" Tab Tab Tab Tab
wait_for "leave field" 5  # the footer's key for a focused field
step "Collect pane, collecting, the cursor in the seed field"
tmux send-keys -t "$SESSION" Space
wait_for "STOPPED" 10
sleep 0.5
step "after space with the seed field focused (the collection stopped)"
capture | grep -qF "leave field" && echo "the cursor is still in the seed field"
capture | grep -qF "seed ▊  0 " && echo "the seed field still reads 0: the space stopped motion and was not typed"

tmux send-keys -t "$SESSION" F6
sleep 1
step "Logs pane"

tmux send-keys -t "$SESSION" C-q
wait_for "EXITED-0" 30
step "after ctrl+q (safe shutdown)"
echo
echo "P0 file written by the UI:"
cat "$WORK/data/objects/cube/p0.json" | head -12
