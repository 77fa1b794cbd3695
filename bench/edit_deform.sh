#!/usr/bin/env bash
# Deformations against ground truth (issue 16): synthesize the column, the rod and the toy, and
# their exactly deformed versions (scenes/edit_gt/{column_twist,rod_bend,toy_stretch,column_lattice}.ron);
# train column + rod + toy with one shared renderer; run edits/gt_deform_*.ron; score each edited
# volume on the deformed scene's test views (the field's sRGB blend on white, --spp 4): whole image,
# object pixels, and the pixels the deformation changes (where the deformed ground truth differs
# from the undeformed one), next to the undeformed volume's own scores; against the relit ground
# truth (the deformed surface shaded with its own normals) and the carried one (*_carried.ron:
# shaded with the undeformed normals, as the baked lighting of a feature volume moves with it).
# Output in out/deform/.
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_TRAIN=${SECONDS_TRAIN:-240}
SPP=${SPP:-4}
CNERF=${CNERF:-target/release/cnerf}
O=out/deform
mkdir -p "$O/data" "$O/eval"
for s in column column_twist column_lattice rod rod_bend toy toy_stretch column_twist_carried column_lattice_carried rod_bend_carried toy_stretch_carried; do
  [ -f "$O/data/$s/transforms_test.json" ] || "$CNERF" synth scenes/edit_gt/$s.ron --out "$O/data/$s" > /dev/null
done
[ -f "$O/run/renderer.safetensors" ] || "$CNERF" train "$O/data/column" "$O/data/rod" "$O/data/toy" --out "$O/run" --seconds "$SECONDS_TRAIN" > "$O/train.log" 2>&1
R=$O/run/renderer.safetensors
field() { grep '^PSNR' "$1" | sed -E "s/.*$2 ([0-9.]+) dB.*/\1/"; }
printf '%-9s %-8s %-8s %8s %8s %8s   %s\n' case volume "truth" whole object changed "undeformed volume on its own scene: whole / object"
for c in twist:column:column_twist bend:rod:rod_bend stretch:toy:toy_stretch lattice:column:column_lattice; do
  IFS=: read -r name vol gt <<< "$c"
  [ -f "$O/eval/$vol.log" ] || "$CNERF" eval "$O/run/volumes/$vol.safetensors" --renderer "$R" --data "$O/data/$vol" --spp "$SPP" --out "$O/eval/$vol.json" > "$O/eval/$vol.log"
  "$CNERF" edit "edits/gt_deform_$name.ron" > "$O/eval/edit_$name.log"
  for truth in relit carried; do
    g=$gt; [ $truth = carried ] && g=${gt}_carried
    "$CNERF" eval "$O/edited/$name.safetensors" --renderer "$R" --data "$O/data/$g" --changed-against "$O/data/$vol" --spp "$SPP" --out "$O/eval/$name-$truth.json" > "$O/eval/$name-$truth.log"
    printf '%-9s %-8s %-8s %8s %8s %8s   %s / %s\n' "$name" "$vol" $truth "$(field "$O/eval/$name-$truth.log" PSNR)" "$(field "$O/eval/$name-$truth.log" object)" "$(field "$O/eval/$name-$truth.log" changed)" "$(field "$O/eval/$vol.log" PSNR)" "$(field "$O/eval/$vol.log" object)"
  done
done
grep -h "operations\[0\]" "$O"/eval/edit_*.log
