#!/bin/bash
# A hexa-mpc sweep as a Slurm array job, one task per shard, and the merge as a job that
# runs once every shard has finished:
#
#   jid=$(sbatch --parsable examples/slurm/sweep.sbatch)
#   sbatch --dependency=afterok:$jid --wrap \
#     "hexa-mpc sweep --merge out/figure8/sweep-shard-*-of-16 --out out/figure8/sweep"
#
# Each task takes its shard from SLURM_ARRAY_TASK_ID, SLURM_ARRAY_TASK_MIN and
# SLURM_ARRAY_TASK_COUNT (no --shard needed) and writes out/<name>/sweep-shard-i-of-n.
# Run i of the sweep depends on ([sweep] seed, i) alone, so the merged result is the one a
# single machine gives. --resume skips a shard whose complete output is already there:
# resubmitting the array after a partial failure reruns only the shards that are missing.
# --allow-divergence: a diverged run is one of the sweep's results, so its shard exits 0
# (without it, 3) and the merge's afterok dependency holds.
#SBATCH --job-name=hexa-sweep
#SBATCH --array=1-16
#SBATCH --cpus-per-task=2
#SBATCH --time=00:30:00
#SBATCH --output=slurm-%A_%a.out

set -euo pipefail
hexa-mpc sweep problems/figure8.toml --runs 2000 --jobs "${SLURM_CPUS_PER_TASK:-1}" --resume --allow-divergence --quiet
