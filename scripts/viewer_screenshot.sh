#!/usr/bin/env bash
# Opens a recording in the Rerun viewer of the pinned SDK version under Xvfb (software Vulkan
# through Mesa's lavapipe, no GPU or display needed) and saves a screenshot of the window.
# Needs: apt install xvfb xdotool imagemagick mesa-vulkan-drivers libvulkan1 libegl1
#        libgl1-mesa-dri libxkbcommon-x11-0; pip install rerun-sdk==0.36.3; the recording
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
viewer=
cleanup() {
  [ -n "$viewer" ] && kill "$viewer" 2>/dev/null || true
  kill "$xvfb" 2>/dev/null || true
}
trap cleanup EXIT
export DISPLAY=$display
sleep 1
python3 -m rerun analytics disable >/dev/null 2>&1 || true
WGPU_BACKEND=vulkan python3 -m rerun "$rrd" >/dev/null 2>&1 &
viewer=$!
for _ in $(seq 1 120); do
  if xdotool search --name "Rerun" >/dev/null 2>&1; then break; fi
  sleep 0.5
done
win=$(xdotool search --name "Rerun" | head -n1)
xdotool windowmove "$win" 0 0 windowsize "$win" 1600 1000
# Software rendering is slow: give the viewer time to load the file and draw every view.
sleep "${SETTLE_S:-25}"
tmp="$out.tmp.png"
import -window root "$tmp"
mv "$tmp" "$out"
echo "wrote $out"
