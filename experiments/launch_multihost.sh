#!/usr/bin/env bash
# Example: one `jaxplace evaluate` split over several processes (hosts), each with its
# local devices (jaxplace.base.devices.initialize_from_env reads the environment below).
# Every process builds the same setup, simulates its share of the trajectories and
# writes OUT.shards/part-I-of-N.npz; process 0 merges them into OUT, the same files a
# run of one process writes. OUT must be on a file system all processes see.
#
# Plain launch, N processes on this machine or on hosts you start them on yourself:
#   experiments/launch_multihost.sh N OUT [evaluate flags...]
#   e.g. experiments/launch_multihost.sh 2 results-2proc --trajectories 100000 --chunk 50000
# Under SLURM (srun sets SLURM_NTASKS, SLURM_PROCID, ...; jax.distributed reads them):
#   srun --ntasks=8 --gpus-per-task=1 jaxplace evaluate --trajectories 1000000 --out results-slurm
set -euo pipefail
n=${1:?number of processes}
out=${2:?output folder}
shift 2
port=${JAXPLACE_PORT:-$((20000 + RANDOM % 20000))}
export JAX_COORDINATOR_ADDRESS=${JAX_COORDINATOR_ADDRESS:-127.0.0.1:$port}
export JAX_NUM_PROCESSES=$n
pids=()
for ((i = n - 1; i >= 0; i--)); do
  JAX_PROCESS_ID=$i jaxplace evaluate --out "$out" --quiet "$@" &
  pids+=($!)
done
status=0
for pid in "${pids[@]}"; do wait "$pid" || status=$?; done
exit $status
