#!/usr/bin/env bash
# Edits in an unbounded scene (issue 17): synthesize the opaque garden_synth, the masked toy and the
# garden without its ball; train garden + toy with one shared renderer (the garden contracted, the
# toy in its box: --space auto); remove the ball and score it against the ball-less ground truth on
# the pixels the removal changes; insert the toy standing on the ground. Output in out/ub/.
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_TRAIN=${SECONDS_TRAIN:-120}
if [ -n "${CNERF:-}" ]; then cnerf=$CNERF; else cargo build --release --quiet; cnerf=target/release/cnerf; fi
$cnerf synth scenes/garden_synth.ron --out out/ub/data/garden
$cnerf synth scenes/edit_gt/toy.ron --out out/ub/data/toy
$cnerf synth scenes/edit_gt/garden_noball.ron --out out/ub/data/garden_noball
$cnerf train out/ub/data/garden out/ub/data/toy --out out/ub/run --seconds "$SECONDS_TRAIN"
R=out/ub/run/renderer.safetensors
echo "garden, unedited:"
$cnerf eval out/ub/run/volumes/garden.safetensors --renderer $R --data out/ub/data/garden --out out/ub/eval_garden.json | grep '^PSNR'
$cnerf edit edits/ub_remove.ron > out/ub/edit_remove.log
echo "garden with the ball removed, against garden_noball (changed: where the two ground truths differ):"
$cnerf eval out/ub/edited/remove.safetensors --renderer $R --data out/ub/data/garden_noball --changed-against out/ub/data/garden --out out/ub/eval_remove.json | grep '^PSNR'
echo "the unedited garden against garden_noball (what doing nothing scores):"
$cnerf eval out/ub/run/volumes/garden.safetensors --renderer $R --data out/ub/data/garden_noball --changed-against out/ub/data/garden --out out/ub/eval_remove_nothing.json | grep '^PSNR'
$cnerf edit edits/ub_insert.ron > out/ub/edit_insert.log
echo "toy inserted: renders in out/ub/edited/insert"
