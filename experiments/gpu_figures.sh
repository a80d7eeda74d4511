#!/usr/bin/env bash
# The GPU figures of BENCHMARKS.md, each bounded by `timeout` so that one slow benchmark
# cannot take the others' time: first the closed-loop figures measured before the
# evaluated inner loops ran their first iterations inline on a GPU (sim.bounded), then
# tune (measured on an H200 only; its target names an H100), then the rest.
# Run from the repository root on a machine with one GPU (jax with CUDA, mujoco and
# mujoco-mjx installed):
#   experiments/gpu_figures.sh [OUT_DIR]        (default experiments/results)
# Every benchmark writes its JSON (with the machine record: device, host, versions,
# load average) into OUT_DIR and its log beside it as log_<name>.txt; a benchmark that
# fails or runs out of time leaves the others' files in place (bench_mjx, bench_tune
# and bench_cache also keep their finished parts; bench_blackbox its finished spaces).
# At most about 28 minutes in all; ONLY="evaluate loop sweep", ONLY="tune plain physics",
# ONLY=cache and ONLY=blackbox (names below) split it into four calls of a lent machine
# that stops a command after 10 minutes.
#
#   loop      issue "MJX robots": closed loop, MJX against kinematic robots (section 5)
#   sweep     section 4: 16 combinations vmapped against one after another, 8 homes
#   plain     section 7: public entry points called plainly against jitted
#   evaluate  issue "scale-out": evaluate, 100,000 trajectories, one GPU (section 3/8); the stages
#             before the simulation (world tables, Q-learning, trajectories) twice: with compilation
#             and compiled (issue 25 item 3)
#   physics   issue "MJX robots": MJX robot steps/s against C MuJoCo (section 5)
#   tune      issue "tune": optimiser steps/s at 64, 256, 1,024 trajectories (section 6)
#   core      issue 25 item 6: the planner core on this code (bench_geodesic parts 2-3: maps/s
#             of fields by kind of map, planner states/s on a shared map; section 2)
#   cache     issue 25 item 4: evaluate --trajectories 60, a first and a second run with
#             the compilation cache against --no-cache (section 10; OUT_DIR/cache_gpu/)
#   blackbox  issue 24 item 3: exact validation objective against cost, gradient against
#             CMA-ES and random search, eight parameters and full space, MIT subject 1
#             (section 11; needs evosax: pip install -e ".[blackbox]"); alone, ONLY=blackbox
set -uo pipefail
out=${1:-experiments/results}
mkdir -p "$out"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
python3 -c "import jax; print('jax', jax.__version__, jax.devices())"

only=" ${ONLY:-evaluate loop sweep tune plain physics cache core blackbox} "

run() {
    local limit=$1 name=$2
    shift 2
    [[ $only == *" $name "* ]] || return 0
    echo "=== $name (limit ${limit} s) $(date +%T): $*"
    timeout "$limit" "$@" >"$out/log_$name.txt" 2>&1
    local rc=$?
    tail -20 "$out/log_$name.txt"
    echo "=== $name: exit $rc $(date +%T)"
}

run 100 evaluate python3 experiments/bench_evaluate.py --trajectories 100000 --chunk 50000 --repeat 2 --stage-runs 2 \
    --out "$out/bench_evaluate_gpu_100k.json"
run 240 loop python3 experiments/bench_mjx.py --skip physics,backend --trajectories 16384 --chunk 16384 \
    --max-time 600 --substeps 4,1 --repeat 2 --out "$out/bench_mjx_gpu_loop.json"
run 120 sweep python3 experiments/bench_sweep.py --envs home_0,home_1,home_2,home_3,home_4,home_5,home_6,home_7 \
    --trajectories 1024 --max-time 600 --chunk 16384 --out "$out/bench_sweep_gpu.json"
run 150 tune python3 experiments/bench_tune.py --trajectories 64,256,1024 --lanes 16 --repeats 3 \
    --out "$out/bench_tune_gpu.json"
run 60 plain python3 experiments/bench_plain_calls.py --reps 30 --out "$out/bench_plain_calls_gpu.json"
run 100 physics python3 experiments/bench_mjx.py --skip loop --batches 1024,8192,32768 --steps 1000 \
    --c-steps 100 --backend-steps 100 --repeat 3 --out "$out/bench_mjx_gpu_physics.json"
run 300 cache python3 experiments/bench_cache.py --trajectories 60 --rounds 3 --max-time 240 \
    --out "$out/cache_gpu"
run 150 core python3 experiments/bench_geodesic.py --skip fields --out "$out/bench_geodesic_gpu_core.json"
run 560 blackbox python3 experiments/bench_blackbox.py --population 32 --out "$out/bench_blackbox_gpu.json"
