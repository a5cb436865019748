#!/usr/bin/env bash
# Runs a `selectfusion study` as a Slurm job array, one shard per task, then merges the shards
# into study.md, study.csv and study.json (the same files as one unsharded run):
#   scripts/slurm/submit_study.sh SHARDS OUT_DIR [study options...]
# e.g. scripts/slurm/submit_study.sh 8 recordings/study-vio --task vio --seeds 0,1,2
# Prints the array's and the merge's job ids. SF_BIN overrides the binary
# (default target/release/selectfusion); extra sbatch options go in SF_SBATCH_ARGS.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
[ $# -ge 2 ] || { sed -n 2,8p "$0"; exit 2; }
shards="$1"; out="$2"; shift 2
bin="$(realpath "${SF_BIN:-$here/../../target/release/selectfusion}")"
[ -x "$bin" ] || { echo "no selectfusion binary at $bin (cargo build --release)" >&2; exit 1; }
mkdir -p "$out"
out="$(realpath "$out")"
# The study's options, one per line (sequence specs hold '&' and ',' that sbatch's --export
# would split).
printf '%s\n' "$@" > "$out/study-args.txt"
# shellcheck disable=SC2086  # SF_SBATCH_ARGS is a list of options
# Jobs run in this folder, so relative model and sequence paths mean what they mean here.
array=$(sbatch --parsable ${SF_SBATCH_ARGS:-} --array="1-$shards" --output="$out/%x-%A_%a.out" \
  --export=ALL,SF_BIN="$bin",SF_OUT="$out" "$here/study_array.sbatch")
array="${array%%;*}"
# shellcheck disable=SC2086
merge=$(sbatch --parsable ${SF_SBATCH_ARGS:-} --job-name=sf-study-merge \
  --dependency="afterok:$array" --output="$out/%x-%j.out" \
  --wrap="'$bin' study merge '$out' --out-dir '$out'")
echo "array job $array ($shards shards), merge job ${merge%%;*}; results in $out"
