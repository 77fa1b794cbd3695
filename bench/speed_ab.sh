#!/usr/bin/env bash
# Side-by-side training speed of two cnerf binaries, alternating A B A B ... in one run (this
# machine's speed drifts minute to minute, so only ratios within one round mean anything).
#
#   bench/speed_ab.sh BIN_A BIN_B [ROUNDS=3] [SECONDS=20] [DATA=../shared/data/spheres]
#
# Each run trains DATA for SECONDS with 80 % of the budget at 128^3 (16/32/64 briefly first) and
# prints, from its summary.json, the 128^3 stage's samples/s and ms per step by phase. Then both
# binaries render the last run's test views, alternating, ROUNDS times each: mean ms per frame.
set -euo pipefail
a=$1; b=$2; rounds=${3:-3}; secs=${4:-20}; data=${5:-../shared/data/spheres}
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
a=$(realpath "$a"); b=$(realpath "$b")
cfg="$(dirname "$(realpath "$0")")/speed.ron"
printf '%-6s %-5s %12s %9s %9s %9s %9s %9s\n' round bin "M samples/s" "rays ms" "scatter" "adam" "occ" "total"
for r in $(seq 1 "$rounds"); do
  for which in A B; do
    bin=$a; [ "$which" = B ] && bin=$b
    rm -rf "$tmp/run"
    "$bin" train "$data" --out "$tmp/run" --config "$cfg" --seconds "$secs" >/dev/null 2>&1
    python3 - "$tmp/run/summary.json" "$r" "$which" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
g = s["stages"][-1]; n = max(g["steps"], 1); p = g["step_phases"]
ms = lambda x: 1e3 * x / n
tot = ms(p["rays"] + p["scatter"] + p["adam"] + g["occupancy_seconds"])
print(f'{sys.argv[2]:<6} {sys.argv[3]:<5} {g["samples_per_second"]/1e6:12.3f} {ms(p["rays"]):9.2f} {ms(p["scatter"]):9.2f} {ms(p["adam"]):9.2f} {ms(g["occupancy_seconds"]):9.2f} {tot:9.2f}')
PY
  done
done
echo "render: mean ms per frame over the test views of the last run (spheres: 25 views, 200x200, 128^3)"
for r in $(seq 1 "$rounds"); do
  for which in A B; do
    bin=$a; [ "$which" = B ] && bin=$b
    rm -rf "$tmp/r"
    ms=$("$bin" render "$tmp/run" --out "$tmp/r" 2>&1 | sed -n 's/^mean \([0-9.]*\) ms.*/\1/p')
    printf '%-6s %-5s %8s ms/frame\n' "$r" "$which" "$ms"
  done
done
