#!/usr/bin/env bash
# Error against run time of each scene encoding on one dataset, side by side:
#   bench/encodings.sh [DATASET] [SECONDS]   (default ../shared/data/spheres, 300)
# Trains `--encoding volume` and `--encoding hash` one after another for the same budget (CPU),
# scores each on the dataset's whole test split (`cnerf eval`), then `cnerf compare` writes one
# PSNR-against-seconds plot with both curves and a table (PSNR at 15/60/120/300 s on the runs'
# evaluation views, samples/s, training-state and file bytes) into out/encodings/<dataset>/.
set -euo pipefail
cd "$(dirname "$0")/.."
DATA="${1:-../shared/data/spheres}"
SECONDS_TRAIN="${2:-300}"
NAME="$(basename "$DATA")"
OUT="out/encodings/$NAME"
cargo build --release --quiet
BIN=target/release/cnerf
mkdir -p "$OUT"
for enc in volume hash; do
  "$BIN" train "$DATA" --encoding "$enc" --seconds "$SECONDS_TRAIN" --out "$OUT/$enc"
  "$BIN" eval "$OUT/$enc" | tail -1 | sed "s/^/$enc (all test views): /" | tee -a "$OUT/eval.txt"
done
"$BIN" compare "$OUT/volume" "$OUT/hash" --out "$OUT"
