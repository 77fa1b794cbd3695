#!/usr/bin/env bash
# The cnerf demo: synthesize three example scenes, train two of them together (one shared renderer,
# coarse to fine), fit the third against the frozen renderer, render its test views, print the PSNR
# table and write the error-vs-time plot, then edit: insert and duplicate an object of one scene in
# the other and render it. A few minutes on 2 cores. Output in ${OUT:-out/demo}.
set -euo pipefail
cd "$(dirname "$0")"
OUT=${OUT:-out/demo}
SECONDS_TRAIN=${SECONDS_TRAIN:-90}
SECONDS_FIT=${SECONDS_FIT:-45}
cargo build --release --quiet
cnerf=target/release/cnerf
mkdir -p "$OUT"
for s in tabletop room tabletop2; do
  $cnerf synth scenes/$s.ron --out "$OUT/data/$s"
done
$cnerf train "$OUT/data/tabletop" "$OUT/data/room" --out "$OUT/shared" --seconds "$SECONDS_TRAIN"
$cnerf fit --renderer "$OUT/shared/renderer.safetensors" "$OUT/data/tabletop2" --out "$OUT/fit" --seconds "$SECONDS_FIT"
$cnerf render "$OUT/fit" --out "$OUT/renders"
$cnerf eval "$OUT/fit"
# The edit: the tabletop's striped can inserted into the room and duplicated, the ball inserted too,
# rendered before and after (edits/demo.ron; its paths point at out/demo, rewritten for another $OUT).
script=edits/demo.ron
if [ "$OUT" != out/demo ]; then
  script="$OUT/demo_edit.ron"
  sed "s#\.\./out/demo#$(cd "$OUT" && pwd)#g" edits/demo.ron > "$script"
fi
$cnerf edit "$script"
echo "plots: $OUT/shared/psnr_vs_time.png $OUT/fit/psnr_vs_time.png; renders: $OUT/renders/; edit: $OUT/edit/before/ -> $OUT/edit/after/"
