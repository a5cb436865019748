#!/bin/sh
# Renders the room takes the relocalization probe trains on (as the shipped reloc recipes) and
# packs them into $DIR/room.npz. Usage: scripts/reloc_probe/export.sh [selectfusion binary]
set -e
SF=${1:-target/release/selectfusion}
DIR=${DIR:-/tmp/reloc_probe}
mkdir -p "$DIR/room"
for k in $(seq 0 19); do "$SF" generate --world room --seed 1 --take $k --frames 100 --width 64 --height 64 --out "$DIR/room/t$k.mcap" >/dev/null; done
for k in 20 100 101 102; do "$SF" generate --world room --seed 1 --take $k --frames 300 --width 64 --height 64 --out "$DIR/room/t$k.mcap" >/dev/null; done
for k in $(seq 21 99) $(seq 200 320); do "$SF" generate --world room --seed 1 --take $k --frames 50 --width 64 --height 64 --out "$DIR/room/t$k.mcap" >/dev/null; done
DIR="$DIR" python3 "$(dirname "$0")/prep.py"
