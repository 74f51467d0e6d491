#!/bin/bash
# A SLURM job array whose tasks share one results folder (e.g. on a network filesystem).
#
#   sbatch --array=0-7 examples/slurm/sweep.sbatch data/meshes results/meshes
#
# Every task runs the same command: objects are claimed one at a time through lock files in
# results/meshes/claims/, so the tasks split the work between them however long each object
# takes, and a task that dies (preempted, out of memory, node failure) leaves a claim that the
# others take over once it is older than --claim-timeout (at once for a dead pid on the same
# node). The last task to finish writes summary.json / summary.csv / grasps.* / errors.jsonl
# for the whole folder; rebuild them at any time with
#
#   python -m graspd_jax.sweep --summarize-only results/meshes
#
# Resubmitting the same array resumes: finished objects (same mesh, settings and package
# versions) are skipped, failed ones retried.
#SBATCH --job-name=graspd-sweep
#SBATCH --gres=gpu:1
#SBATCH --cpus-per-task=8
#SBATCH --mem=32G
#SBATCH --time=04:00:00
#SBATCH --output=%x-%A_%a.out
set -euo pipefail

MESHES=${1:?usage: sbatch --array=0-N sweep.sbatch MESH_FOLDER RESULTS_FOLDER}
OUT=${2:?usage: sbatch --array=0-N sweep.sbatch MESH_FOLDER RESULTS_FOLDER}

# compiled steps are reused across tasks and resubmissions
export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$OUT/.jax_cache}
# SDF grids and CoACD decompositions: per node (fast local disk) unless set
export GRASPD_JAX_CACHE=${GRASPD_JAX_CACHE:-${TMPDIR:-/tmp}/graspd_jax_cache}

# The exit status is that of the sweep: 0 done, 3 when an object failed in the optimiser
# or the evaluation (see errors.jsonl), 2 for bad settings (every task stops at once).
srun python -m graspd_jax.sweep "$MESHES" --out "$OUT" --grasps 32 --steps 400 \
    --claim-timeout 600 --quiet
