#!/usr/bin/env bash
# PSNR against training time in the field's convention (issue: measure like the field): for each
# dataset and budget, `cnerf train --seconds S` (its own run: the schedule scales with the budget),
# then `cnerf eval` on every test view, sRGB-space blend on white, whole image and object pixels.
# Usage: bench/budget_table.sh [DATASET...]  (default: ../shared/data/spheres ../shared/data/cornell)
# BUDGETS="15 60 120 300 600" CNERF=target/release/cnerf OUT=out/budget
set -euo pipefail
cd "$(dirname "$0")/.."
CNERF=${CNERF:-target/release/cnerf}
OUT=${OUT:-out/budget}
BUDGETS=${BUDGETS:-"15 60 120 300 600"}
DATASETS=("$@")
[ ${#DATASETS[@]} -gt 0 ] || DATASETS=(../shared/data/spheres ../shared/data/cornell)
mkdir -p "$OUT"
printf '%-10s %6s %10s %10s %8s %12s\n' dataset budget whole object SSIM "M samples/s"
for ds in "${DATASETS[@]}"; do
  name=$(basename "$ds")
  for s in $BUDGETS; do
    run="$OUT/$name-$s"
    "$CNERF" train "$ds" --out "$run" --seconds "$s" > "$run.train.log" 2>&1
    line=$("$CNERF" eval "$run" | tee "$run.eval.log" | grep '^PSNR')
    whole=$(echo "$line" | awk '{print $2}')
    object=$(echo "$line" | awk '{print $5}')
    ssim=$(echo "$line" | awk '{print $8}')
    sps=$(grep -o '[0-9.]* M samples/s' "$run.train.log" | awk '{print $1}')
    printf '%-10s %5ss %7s dB %7s dB %8s %12s\n' "$name" "$s" "$whole" "$object" "$ssim" "$sps"
  done
done
