#!/usr/bin/env bash
# Training speed of two cnerf binaries measured at the same time: A and B train together, one
# thread each (RAYON_NUM_THREADS=1), same seed and steps (so the same work), so both see the same
# drift of this machine's speed (alternating runs, as bench/speed_ab.sh does, swing ±10 %; most
# pairs agree within 2-3 %, an odd round by 10 %: read several). Use it for byte-identical changes (the same samples), where the work per step is equal.
#
#   bench/speed_pair.sh BIN_A BIN_B [ROUNDS=3] [STEPS=3000] [DATA=../shared/data/spheres]
#
# Each round prints, from both runs' summary.json, the 128^3 stage's ms per step by phase (one
# thread: about twice the two-thread figures). The config is bench/speed.ron: 80 % of the
# steps at 128^3 (16/32/64 briefly first), no evaluation or checkpoints.
set -euo pipefail
a=$(realpath "$1"); b=$(realpath "$2"); rounds=${3:-3}; steps=${4:-3000}; data=${5:-../shared/data/spheres}
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
cfg="$(dirname "$(realpath "$0")")/speed.ron"
for r in $(seq 1 "$rounds"); do
  RAYON_NUM_THREADS=1 "$a" train "$data" --steps "$steps" --config "$cfg" --out "$tmp/A" >/dev/null 2>&1 &
  pa=$!
  RAYON_NUM_THREADS=1 "$b" train "$data" --steps "$steps" --config "$cfg" --out "$tmp/B" >/dev/null 2>&1 &
  pb=$!
  wait "$pa"; wait "$pb"
  python3 - "$tmp/A/summary.json" "$tmp/B/summary.json" "$r" <<'PY'
import json, sys
out = []
for f, w in zip(sys.argv[1:3], "AB"):
    s = json.load(open(f)); g = s["stages"][-1]; n = max(g["steps"], 1); p = g["step_phases"]
    ms = lambda x: 1e3 * x / n
    tot = ms(p["rays"] + p["scatter"] + p["adam"] + g["occupancy_seconds"])
    out.append(f'{w}: rays {ms(p["rays"]):.2f} scatter {ms(p["scatter"]):.2f} adam {ms(p["adam"]):.2f} occ {ms(g["occupancy_seconds"]):.2f} total {tot:.2f}')
print(f"round {sys.argv[3]}  " + "  |  ".join(out))
PY
  rm -rf "$tmp/A" "$tmp/B"
done
