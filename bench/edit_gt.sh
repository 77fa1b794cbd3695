#!/usr/bin/env bash
# Edits against ground truth (issue 4): synthesize the toy, the table and the four ground-truth
# composites of scenes/edit_gt/ (insert, duplicate, move, remove), train toy + table with one shared
# renderer, run the edits of edits/gt_*.ron and score each edited volume on the composite's test views,
# next to the unedited scenes. Output in out/gt/ (the paths the gt_*.ron scripts name).
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_TRAIN=${SECONDS_TRAIN:-240}
# CNERF=path/to/cnerf runs that binary instead of building this checkout's
if [ -n "${CNERF:-}" ]; then cnerf=$CNERF; else cargo build --release --quiet; cnerf=target/release/cnerf; fi
for s in toy table insert duplicate move remove; do
  $cnerf synth scenes/edit_gt/$s.ron --out out/gt/data/$s
done
$cnerf train out/gt/data/toy out/gt/data/table --out out/gt/run --seconds "$SECONDS_TRAIN"
R=out/gt/run/renderer.safetensors
psnr() { $cnerf eval "$1" --renderer $R --data "$2" --out "$3" | grep '^PSNR' | awk '{print $2}'; }
printf '%-16s %-28s %s\n' scene "against" "PSNR (dB)"
printf '%-16s %-28s %s\n' toy "toy (unedited)" "$(psnr out/gt/run/volumes/toy.safetensors out/gt/data/toy out/gt/eval_toy.json)"
printf '%-16s %-28s %s\n' table "table (unedited)" "$(psnr out/gt/run/volumes/table.safetensors out/gt/data/table out/gt/eval_table.json)"
for e in insert duplicate move remove move_patched remove_patched; do
  gt=${e%_patched}
  $cnerf edit edits/gt_$e.ron > out/gt/edit_$e.log
  printf '%-16s %-28s %s\n' "$e" "scenes/edit_gt/$gt.ron" "$(psnr out/gt/edited/$e.safetensors out/gt/data/$gt out/gt/eval_$e.json)"
done
