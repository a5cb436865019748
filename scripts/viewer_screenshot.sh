#!/usr/bin/env bash
# A screenshot of a recording in the Rerun viewer of the pinned SDK version, taken by the viewer
# itself (`--screenshot-to`) under Xvfb with Mesa's software Vulkan (no GPU or display needed).
# Needs: apt install xvfb imagemagick mesa-vulkan-drivers libvulkan1 libegl1 libgl1-mesa-dri
#        libxkbcommon-x11-0; pip install rerun-sdk==0.36.3; the recording
#        (cargo run --release -- demo).
# Usage: scripts/viewer_screenshot.sh [recording.rrd] [out.png]
#        (defaults recordings/demo.rrd, assets/screenshots/viewer.png)
set -euo pipefail
rrd=${1:-recordings/demo.rrd}
out=${2:-assets/screenshots/viewer.png}
mkdir -p "$(dirname "$out")"
export XDG_RUNTIME_DIR=$(mktemp -d)
chmod 700 "$XDG_RUNTIME_DIR"
display=:${XVFB_DISPLAY:-98}
Xvfb "$display" -screen 0 1600x1000x24 >/dev/null 2>&1 &
xvfb=$!
trap 'kill "$xvfb" 2>/dev/null || true' EXIT
sleep 1
python3 -m rerun analytics disable >/dev/null 2>&1 || true
raw=$(mktemp --suffix=.png)
# The viewer exits with a non-zero status after saving the screenshot; the file is the check.
DISPLAY=$display python3 -m rerun "$rrd" --screenshot-to "$raw" --window-size 1600x960 \
    --port "${RERUN_PORT:-9881}" >/dev/null 2>&1 || true
[ -s "$raw" ] || { echo "the viewer wrote no screenshot" >&2; exit 1; }
# The viewer renders at twice the logical size; halve it for the README.
convert "$raw" -resize 50% "$out.tmp.png"
mv "$out.tmp.png" "$out"
rm -f "$raw"
echo "wrote $out"
