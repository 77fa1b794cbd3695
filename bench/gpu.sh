#!/usr/bin/env bash
# bench/gpu.sh: build cnerf and measure the wgpu backend against the CPU on a machine with a GPU,
# side by side in one run (training samples/s over a coarse-to-fine run, render ms per 200x200
# frame at 128^3). Takes under five minutes: about 1-2 min to build, 2 x SECONDS_TRAIN of
# training, a few seconds of rendering.
#
#   bench/gpu.sh                      # uses ../shared/data/spheres, else synthesises tabletop
#   DATA=path/to/dataset SECONDS_TRAIN=30 bench/gpu.sh
#   CNERF_BIN=path/to/cnerf bench/gpu.sh   # skip the build (a machine without cargo)
#
# Needs a Vulkan (or Metal / DX12) driver: `cnerf info --backends` (printed first) must list a
# hardware adapter, or the wgpu figures are llvmpipe's. Results go to $OUT (default bench/out).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-bench/out}
mkdir -p "$OUT"
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-$(mktemp -d)}
BIN=${CNERF_BIN:-}
if [ -z "$BIN" ]; then
  cargo build --release --bin cnerf
  BIN=${CARGO_TARGET_DIR:-target}/release/cnerf
fi
"$BIN" info --backends | tee "$OUT/backends.txt"
DATA=${DATA:-../shared/data/spheres}
if [ ! -f "$DATA/transforms_train.json" ]; then
  DATA=$OUT/tabletop
  [ -f "$DATA/transforms_train.json" ] || "$BIN" synth scenes/tabletop.ron --out "$DATA" --width 200 --height 200 --train 60 --val 1 --test 5 --spp 1
fi
timeout 200 "$BIN" bench --data "$DATA" --seconds "${SECONDS_TRAIN:-30}" --frames 5 --backend cpu --backend wgpu 2>&1 | tee "$OUT/bench.txt"
