#!/bin/bash
# One member of bench_sweep's scene (study_case2, l0 = 0.01, 0.1 s relaxed start + 0.3 s, h = 0.15 m)
# run at an old commit and at HEAD, one after the other: the stepping seconds (summary.json's
# run_time_s) say how much of a change in a benchmark is the machine's rather than the code's.
#   bash experiments/host_control.sh [REV]     # REV default 1cf0ed3 (the first bench_sweep table's)
#   REVERSE=1 bash experiments/host_control.sh # HEAD first (a second run right after a first is often slower)
# Appends one line per commit to experiments/results/host_control.txt.
set -euo pipefail
cd "$(dirname "$0")/.." && . .venv/bin/activate
REV=${1:-1cf0ed3}; OUT=experiments/results/host_control.txt; WT=$(mktemp -d)/old
git worktree add -f "$WT" "$REV" > /dev/null 2>&1
order=("$WT" "$PWD"); [ -n "${REVERSE:-}" ] && order=("$PWD" "$WT")
for w in "${order[@]}"; do
  d=$(mktemp -d)/m
  (cd "$w" && PYTHONPATH="$w" python -m mpsjax run study_case2 --set l0=0.01 --set run.settle_time=0.1 --set run.end_time=0.3 \
     --set baffles.0.height=0.15 --set run.progress=false --out "$d" > /dev/null 2>&1) || true
  python -c "import json, sys; s = json.load(open('$d/summary.json')); print('$(date -u +%F\ %H:%M)', sys.argv[1], s['status'], 'run_time_s', round(s['run_time_s'], 1), 'compile_time_s', round(s['compile_time_s'], 1), 'P1', round(s['peaks']['P1'], 3))" \
    "$(git -C "$w" rev-parse --short HEAD)" | tee -a "$OUT"
done
git worktree remove --force "$WT"
