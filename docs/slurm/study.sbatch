#!/bin/bash
# A blockflow study over several nodes of a Slurm cluster: one MPI rank per node, each running
# the study's runs on every core of its node. Rank 0 hands out the runs and writes the files in
# --out, which must be on a file system that the first node sees (any node may read the graph
# and the study, so both must be where every node can read them).
#
#   sbatch docs/slurm/study.sbatch graphs/studies/noise_vs_gain.json out/noise_vs_gain
#
# After a cancelled job, a time limit or a failed node, submit it again with --resume (set
# RESUME=1): the finished runs are kept and only the rest run.
#SBATCH --job-name=blockflow-study
#SBATCH --nodes=4
#SBATCH --ntasks-per-node=1
#SBATCH --cpus-per-task=32
#SBATCH --time=02:00:00
#SBATCH --output=blockflow-study-%j.log
set -euo pipefail

study="${1:?usage: sbatch study.sbatch STUDY.json OUT_DIR}"
out="${2:?usage: sbatch study.sbatch STUDY.json OUT_DIR}"
resume=()
[ "${RESUME:-0}" = 1 ] && resume=(--resume)

# srun starts the ranks (Slurm's PMI); `mpirun -n "$SLURM_NTASKS"` does the same where OpenMPI
# is not built with Slurm support. --jobs: the cores Slurm gave each rank.
srun blockflow study "$study" --out "$out" --jobs "$SLURM_CPUS_PER_TASK" --json "${resume[@]}"
