#!/usr/bin/env bash
# Peak memory and recording size of `selectfusion run` with one VIO model against the run's
# length, at two resolutions; prints the README's memory table (Markdown).
#   scripts/memory_table.sh [frames...]   (default: 500 5000)
#   REPEATS=3 scripts/memory_table.sh     (each run repeated; the peak column lists every run:
#                                          a peak moves by up to about 2 MB between runs)
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${CARGO_TARGET_DIR:-target}/release/selectfusion"
[ -x "$bin" ] || cargo build --release
frames=("${@:-500 5000}")
[ $# -gt 0 ] || frames=(500 5000)
repeats="${REPEATS:-1}"
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
echo "| frames | resolution | peak memory | recording | per frame pair | wall time |"
echo "|---|---|---|---|---|---|"
for size in 192x64 1241x376; do
  w=${size%x*}; h=${size#*x}
  for n in "${frames[@]}"; do
    peaks=()
    for ((r = 0; r < repeats; r++)); do
      /usr/bin/time -v "$bin" run \
        --sequence "synthetic:driving?seed=101&frames=$n&width=$w&height=$h" \
        --model assets/models/vio-hard.safetensors --save "$out/run.rrd" \
        > "$out/log" 2>&1
      rss_kb=$(grep "Maximum resident" "$out/log" | awk '{print $NF}')
      peaks+=("$(echo "scale=1; $rss_kb / 1024" | bc -l)")
    done
    wall=$(grep "Elapsed (wall" "$out/log" | awk '{print $NF}')
    bytes=$(stat -c %s "$out/run.rrd")
    peak_list=$(IFS=/; echo "${peaks[*]}")
    printf "| %s | %s | %s MB | %.1f MB | %d KB | %s |\n" "$n" "$size" "$peak_list" \
      "$(echo "$bytes / 1000000" | bc -l)" $((bytes / 1000 / (n - 1))) "$wall"
  done
done
