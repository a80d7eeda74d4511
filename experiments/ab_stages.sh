#!/usr/bin/env bash
# The stages before the simulation (world tables, Q-learning, trajectories) of two codes
# in the same run, interleaved A B B A per size: A is the package tree OLD_TREE (e.g. a
# `git worktree` of the code before), B this repository's. Both run this repository's
# experiments/bench_evaluate.py (--repeat 0 --stage-runs 2: no simulation; each stage
# with compilation, then compiled), in the same Python, each as a fresh process.
#   experiments/ab_stages.sh OLD_TREE OUT_DIR N [N ...]
set -uo pipefail
old=$(cd "$1" && pwd); out=$2; shift 2
here=$(cd "$(dirname "$0")/.." && pwd)
py=${PYTHON:-python3}
mkdir -p "$out"
for n in "$@"; do
    for side in A B B A; do
        tree=$old; [[ $side == B ]] && tree=$here
        i=1; while [[ -e $out/${side}_${n}_$i.json ]]; do i=$((i + 1)); done
        echo "== $side $n run $i $(date +%T), load $(cut -d' ' -f1-3 /proc/loadavg)"
        PYTHONPATH=$tree $py "$here/experiments/bench_evaluate.py" --trajectories "$n" --repeat 0 --stage-runs 2 \
            --out "$out/${side}_${n}_$i.json" >"$out/${side}_${n}_$i.log" 2>&1 || echo "   failed (see its log)"
        grep -E "world_tables|qlearning|trajectories|before" "$out/${side}_${n}_$i.log" | tr -s ' ' | tr '\n' ' '
        echo
    done
done
