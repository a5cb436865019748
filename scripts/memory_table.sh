#!/usr/bin/env bash
# Peak memory and recording size of `selectfusion run` with one VIO model against the run's
# length, at two resolutions; prints the README's memory table (Markdown).
#   scripts/memory_table.sh [frames...]   (default: 500 5000)
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${CARGO_TARGET_DIR:-target}/release/selectfusion"
[ -x "$bin" ] || cargo build --release
frames=("${@:-500 5000}")
[ $# -gt 0 ] || frames=(500 5000)
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
echo "| frames | resolution | peak memory | recording | per frame pair | wall time |"
echo "|---|---|---|---|---|---|"
for size in 192x64 1241x376; do
  w=${size%x*}; h=${size#*x}
  for n in "${frames[@]}"; do
    /usr/bin/time -v "$bin" run \
      --sequence "synthetic:driving?seed=101&frames=$n&width=$w&height=$h" \
      --model assets/models/vio-hard.safetensors --save "$out/run.rrd" \
      > "$out/log" 2>&1
    rss_kb=$(grep "Maximum resident" "$out/log" | awk '{print $NF}')
    wall=$(grep "Elapsed (wall" "$out/log" | awk '{print $NF}')
    bytes=$(stat -c %s "$out/run.rrd")
    printf "| %s | %s | %d MB | %.1f MB | %d KB | %s |\n" "$n" "$size" $((rss_kb / 1024)) \
      "$(echo "$bytes / 1000000" | bc -l)" $((bytes / 1000 / (n - 1))) "$wall"
  done
done
