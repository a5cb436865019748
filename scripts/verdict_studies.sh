#!/usr/bin/env bash
# The verdict studies: the shipped VIO and LVO models on ten held-out towns (seeds 101-110,
# never seen in training or validation), so the bootstrap over held-out sequences has enough
# of them (study.md's Verdicts section; the default studies have two towns). Writes
# recordings/verdicts-vio and recordings/verdicts-lvo (about 10 minutes on 2 cores), then
# `python3 scripts/readme_results.py` copies their verdict tables into the README.
#   scripts/verdict_studies.sh
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${CARGO_TARGET_DIR:-target}/release/selectfusion"
[ -x "$bin" ] || cargo build --release
towns() { for s in $(seq 101 110); do echo --sequence "synthetic:driving?seed=$s&frames=$1&width=192&height=64$2"; done; }
mapfile -t vio < <(towns 800 "&lidar=0" | tr ' ' '\n')
"$bin" study --task vio "${vio[@]}" --test-sets clean,vision,all,occlusion,blur,missing-image \
  --out-dir recordings/verdicts-vio
mapfile -t lvo < <(towns 400 "" | tr ' ' '\n')
"$bin" study --task lvo "${lvo[@]}" --test-sets clean,vision,all --out-dir recordings/verdicts-lvo
