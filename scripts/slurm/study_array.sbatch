#!/usr/bin/env bash
# One shard of a `selectfusion study` per task of a Slurm job array. Submitted by
# scripts/slurm/submit_study.sh (which also queues the merge); by hand:
#   sbatch --array=1-N --export=ALL,SF_BIN=...,SF_OUT=... study_array.sbatch
# SF_BIN: the selectfusion binary; SF_OUT: the study's output folder (shared by every task),
# holding study-args.txt: the study's options (models, sequences, seeds, test sets), one per
# line, the same for every task. Task I of N runs `study --shard I/N` and writes
# SF_OUT/shard-I-of-N.json.
#SBATCH --job-name=sf-study
#SBATCH --cpus-per-task=2
#SBATCH --output=%x-%A_%a.out
set -euo pipefail
: "${SF_BIN:?set SF_BIN to the selectfusion binary}"
: "${SF_OUT:?set SF_OUT to the study output folder}"
: "${SLURM_ARRAY_TASK_ID:?submit as a job array: sbatch --array=1-N}"
n="${SLURM_ARRAY_TASK_COUNT:?submit as a job array: sbatch --array=1-N}"
args=()
[ -f "$SF_OUT/study-args.txt" ] && mapfile -t args < "$SF_OUT/study-args.txt"
exec "$SF_BIN" study "${args[@]}" --out-dir "$SF_OUT" --shard "$SLURM_ARRAY_TASK_ID/$n"
