#!/usr/bin/env bash
# Starts the live panel under Xvfb (no GPU, no display needed), clicks Play and the
# `missing-image` toggle with xdotool, lets it run, and saves screenshots before and after.
# Needs: apt install xvfb xdotool imagemagick mesa-vulkan-drivers libvulkan1 libegl1
#        libgl1-mesa-dri libxkbcommon-x11-0; a release build (cargo build --release).
# Usage: scripts/panel_screenshot.sh [out-dir]   (default recordings/)
set -euo pipefail
out=${1:-recordings}
mkdir -p "$out"
bin=${SELECTFUSION_BIN:-./target/release/selectfusion}
export XDG_RUNTIME_DIR=$(mktemp -d)
chmod 700 "$XDG_RUNTIME_DIR"
settings=$(mktemp -d)/panel.json
display=:${XVFB_DISPLAY:-97}
Xvfb "$display" -screen 0 1400x900x24 >/dev/null 2>&1 &
xvfb=$!
app=
cleanup() {
  [ -n "$app" ] && kill "$app" 2>/dev/null || true
  kill "$xvfb" 2>/dev/null || true
}
trap cleanup EXIT
export DISPLAY=$display
sleep 1
# The panel with the embedded default (held-out drive, shipped VIO models), fresh settings.
"$bin" app --settings "$settings" &
app=$!
# Wait for the window.
for _ in $(seq 1 60); do
  if xdotool search --name selectfusion >/dev/null 2>&1; then break; fi
  sleep 0.5
done
win=$(xdotool search --name selectfusion | head -n1)
xdotool windowmove "$win" 0 0 windowsize "$win" 1400 900
sleep 2
import -window root "$out/panel_start.png"
# Click Play, then the missing-image toggle (left panel: positions are fixed because the
# sequence/model chooser starts collapsed).
xdotool mousemove ${PLAY_X:-27} ${PLAY_Y:-76} click 1
sleep 4
xdotool mousemove ${TOGGLE_X:-16} ${TOGGLE_Y:-205} click 1
sleep 6
import -window root "$out/panel.png"
# The toggle was saved with the settings: proof the click landed.
python3 - "$settings" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
on = [d["kind"] for d in s["degradations"] if d["enabled"]]
print("enabled degradations after the click:", on)
sys.exit(0 if on == ["missing-image"] else 1)
PY
echo "screenshots: $out/panel_start.png $out/panel.png"
