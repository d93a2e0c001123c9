#!/bin/bash
# warpgran ensemble on a SLURM cluster: one MPI rank per GPU over several nodes.
#   sbatch mpi/slurm_gpu.sbatch configs/x.toml --out /shared/results/x.h5
# Resubmit (or let SLURM requeue) the same command to continue: --resume is always passed.
#SBATCH --job-name=warpgran
#SBATCH --nodes=2
#SBATCH --gpus-per-node=4
#SBATCH --ntasks-per-node=4            # = GPUs per node: one rank per GPU
#SBATCH --cpus-per-task=4
#SBATCH --time=12:00:00
#SBATCH --requeue
##SBATCH --partition=gpu
##SBATCH --account=myproject
set -euo pipefail

# site setup: an MPI that srun can start, and an environment whose mpi4py is built against it
# (mpi/README.md, "Using a system MPI")
# module load openmpi cuda
# source ~/venvs/warpgran/bin/activate

export WARP_CACHE_PATH=${WARP_CACHE_PATH:-$HOME/.cache/warp}   # shared kernel cache; rank 0 compiles first
export OMP_NUM_THREADS=1

# each rank takes cuda:<local rank % GPUs>; do not bind GPUs per task (--gpu-bind=none keeps all visible)
srun --mpi=pmix --gpu-bind=none python -m warpgran.ensemble "$@" --resume --checkpoint-every 600
