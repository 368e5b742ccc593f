#!/usr/bin/env bash
# One shard of a hugdrl experiment per array task; the shards write into the
# same directory, and `hugdrl experiment report OUT` merges them.
#
#   sbatch --array=0-49 scripts/slurm/experiment.sbatch a out/exp-a [flags of `hugdrl experiment a`]
#   hugdrl experiment report out/exp-a      # after the array: report.md, runs.csv, reward.png
#
# The array's ids must run from 0 (--array=0-(n-1)): hugdrl reads its shard
# as SLURM_ARRAY_TASK_ID/SLURM_ARRAY_TASK_COUNT. HUGDRL names the binary
# (default: this checkout's release build).
#SBATCH --job-name=hugdrl-experiment
#SBATCH --cpus-per-task=1
#SBATCH --output=%x-%A_%a.out
set -euo pipefail
EXPERIMENT=${1:?usage: sbatch --array=0-(n-1) experiment.sbatch a|b|c|d|e|f OUT [flags]}
OUT=${2:?usage: sbatch --array=0-(n-1) experiment.sbatch a|b|c|d|e|f OUT [flags]}
shift 2
HUGDRL=${HUGDRL:-target/release/hugdrl}
# One tensor thread per allotted CPU: hugdrl would otherwise take every core
# of the node, whatever the task was given.
export RAYON_NUM_THREADS=${RAYON_NUM_THREADS:-${SLURM_CPUS_PER_TASK:-1}}
exec "$HUGDRL" experiment "$EXPERIMENT" --out "$OUT" "$@"
