#!/usr/bin/env bash
# The verdict studies: the shipped VIO and LVO models on ten held-out towns (seeds 101-110,
# never seen in training or validation), so the bootstrap over held-out sequences has enough
# of them (study.md's Verdicts section; the default studies have two towns). Writes
# recordings/verdicts-vio and recordings/verdicts-lvo (about 8 minutes on 2 cores) and
# recordings/verdicts-vio-kitti (KITTI-shaped drives, about 9 minutes), then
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
# The paper's VIO test trajectories: drives shaped by KITTI 05, 07 and 10 (their real ground
# truth, ../shared/data/kitti_poses), each through three world seeds.
kitti=()
for s in 05:2761 07:1101 10:1201; do
  for w in 201 202 203; do
    kitti+=(--sequence "synthetic:driving?seed=$w&trajectory=../shared/data/kitti_poses/${s%:*}.txt&frames=${s#*:}&width=192&height=64&lidar=0")
  done
done
"$bin" study --task vio "${kitti[@]}" --test-sets clean,vision,all --out-dir recordings/verdicts-vio-kitti
