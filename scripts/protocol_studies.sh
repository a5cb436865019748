#!/usr/bin/env bash
# The paper's protocol (docs/protocol.md) on the shipped VIO models (every strategy with its
# training-seed replicas) and the LVO models:
#   recordings/study-vio      drives shaped by KITTI 05, 07, 10 (real ground truth, each
#                             through world seeds 201-203): clean, vision, all, missing images
#   recordings/verdicts-vio   ten held-out towns (seeds 101-110, 800 frames): clean, vision,
#                             all, occlusion, blur, missing images
#   recordings/study-lvo      the LVO models on the same KITTI-shaped drives: clean, vision, all
#   recordings/verdicts-lvo   ten held-out towns (400 frames): clean, vision, all
# then `python3 scripts/readme_results.py` copies their tables and verdicts into the README.
# About an hour on 2 cores.
#   scripts/protocol_studies.sh
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${CARGO_TARGET_DIR:-target}/release/selectfusion"
[ -x "$bin" ] || cargo build --release
"$bin" study --task vio --drives kitti --test-sets clean,vision,all,missing-image \
  --out-dir recordings/study-vio
"$bin" study --task vio --drives towns --towns 10 \
  --test-sets clean,vision,all,occlusion,blur,missing-image --out-dir recordings/verdicts-vio
"$bin" study --task lvo --drives kitti --test-sets clean,vision,all --out-dir recordings/study-lvo
"$bin" study --task lvo --drives towns --towns 10 --frames 400 --test-sets clean,vision,all \
  --out-dir recordings/verdicts-lvo
