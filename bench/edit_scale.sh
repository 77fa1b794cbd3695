#!/usr/bin/env bash
# The edit suite with scale and rotation (issue: keep an edit's fidelity at any scale and rotation).
# Synthesizes the toy, the table and the ground-truth composites of scenes/edit_gt/insert_s*.ron,
# insert_rot37.ron and duplicate.ron; trains toy + table with one shared renderer; then, per case,
# inserts the toy with the composite's placement and scores on the composite's test views (the
# field's sRGB blend on white): whole image, object pixels, and the pixels the edit changes (where the
# composite differs from the table alone), for
#   baked     the .safetensors output (the toy resampled into the table's grid),
#   instance  the .ron output (the toy kept in its own grid, composited by depth),
#   together  `cnerf render table toy --together --place ...` scored from its EXRs,
# at 1 and 4 rays per pixel, next to the toy's own object-pixel PSNR. The rotation is also scored
# against insert_rot37_carried.ron (the turned toy keeps the shading of its trained pose, as baked
# lighting does), which separates the relighting from what the edit itself loses. Output in out/scale/.
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_TRAIN=${SECONDS_TRAIN:-300}
CNERF=${CNERF:-target/release/cnerf}
O=${OUT:-out/scale}
mkdir -p "$O/data" "$O/edits" "$O/eval"
for s in toy table insert_s030 insert_s045 insert_s060 insert_s100 insert_s150 insert_rot37 insert_rot37_carried duplicate; do
  [ -f "$O/data/$s/transforms_test.json" ] || "$CNERF" synth scenes/edit_gt/$s.ron --out "$O/data/$s" > /dev/null
done
[ -f "$O/run/renderer.safetensors" ] || "$CNERF" train "$O/data/toy" "$O/data/table" --out "$O/run" --seconds "$SECONDS_TRAIN" > "$O/train.log" 2>&1
R=$(realpath "$O/run/renderer.safetensors")
TOY=$(realpath "$O/run/volumes/toy.safetensors")
TABLE=$(realpath "$O/run/volumes/table.safetensors")
# field: the number after a keyword of the eval summary line
field() { grep '^PSNR' "$1" | sed -E "s/.*$2 ([0-9.]+) dB.*/\1/"; }
score() { # name gt log args...
  local name=$1 gt=$2; shift 2
  "$CNERF" eval "$@" --data "$O/data/$gt" --changed-against "$O/data/table" --out "$O/eval/$name.json" > "$O/eval/$name.log"
  printf '%s %s %s' "$(field "$O/eval/$name.log" PSNR)" "$(field "$O/eval/$name.log" object)" "$(field "$O/eval/$name.log" changed)"
}
"$CNERF" eval "$TOY" --renderer "$R" --data "$O/data/toy" --out "$O/eval/toy.json" > "$O/eval/toy.log"
echo "toy alone: object-pixel PSNR $(field "$O/eval/toy.log" object) dB (whole $(field "$O/eval/toy.log" PSNR) dB)"
printf '%-14s %-9s %4s %26s\n' case render spp "whole / object / changed (dB)"
cases=(
  "insert_s030|(translate: (-0.3, -0.35, -0.235), scale: 0.3, pivot: (0.0, 0.0, 0.0))"
  "insert_s045|(translate: (-0.3, -0.35, -0.1975), scale: 0.45, pivot: (0.0, 0.0, 0.0))"
  "insert_s060|(translate: (-0.3, -0.35, -0.16), scale: 0.6, pivot: (0.0, 0.0, 0.0))"
  "insert_s100|(translate: (-0.3, -0.35, -0.06), scale: 1.0, pivot: (0.0, 0.0, 0.0))"
  "insert_s150|(translate: (-0.3, -0.35, 0.065), scale: 1.5, pivot: (0.0, 0.0, 0.0))"
  "insert_rot37|(translate: (-0.3, -0.35, -0.08), scale: 0.6, rotate: (axis: (1.0, 1.0, 2.0), degrees: 37.0), pivot: (0.0, 0.0, 0.0))"
)
for c in "${cases[@]}"; do
  name=${c%%|*}; place=${c#*|}
  cat > "$O/edits/$name.ron" <<RON
Edit(
    renderer: "$R",
    inputs: { "table": File("$TABLE"), "toy": File("$TOY") },
    operations: [ Insert(from: "toy", region: All, into: "table", transform: $place) ],
    outputs: [(volume: "table", file: "$(realpath "$O")/edited/$name.safetensors"), (volume: "table", file: "$(realpath "$O")/edited/$name.ron")],
)
RON
  "$CNERF" edit "$O/edits/$name.ron" > "$O/edits/$name.log"
  for spp in 1 4; do
    printf '%-14s %-9s %4s %s\n' "$name" baked "$spp" "$(score "$name-baked-$spp" "$name" "$O/edited/$name.safetensors" --renderer "$R" --spp $spp)"
    printf '%-14s %-9s %4s %s\n' "$name" instance "$spp" "$(score "$name-instance-$spp" "$name" "$O/edited/$name.ron" --renderer "$R" --spp $spp)"
    "$CNERF" render "$TABLE" "$TOY" --renderer "$R" --together --place "(scale: 1.0)" --place "$place" --data "$O/data/$name" --spp $spp --out "$O/together/$name-$spp" > /dev/null
    printf '%-14s %-9s %4s %s\n' "$name" together "$spp" "$(score "$name-together-$spp" "$name" --images "$O/together/$name-$spp/together")"
  done
done
# duplicate: insert, then Copy within the table (the Copy bakes the insert first, then keeps the copy)
cat > "$O/edits/duplicate.ron" <<RON
Edit(
    renderer: "$R",
    inputs: { "table": File("$TABLE"), "toy": File("$TOY") },
    operations: [
        Insert(from: "toy", region: All, into: "table", transform: (translate: (-0.3, -0.35, -0.16), scale: 0.6, pivot: (0.0, 0.0, 0.0))),
        Copy(volume: "table", region: Box(min: (-0.55, -0.6, -0.3), max: (-0.05, -0.1, 0.1)), to: [(translate: (0.3, 0.3, 0.0))]),
    ],
    outputs: [(volume: "table", file: "$(realpath "$O")/edited/duplicate.safetensors"), (volume: "table", file: "$(realpath "$O")/edited/duplicate.ron")],
)
RON
"$CNERF" edit "$O/edits/duplicate.ron" > "$O/edits/duplicate.log"
for spp in 1 4; do
  printf '%-14s %-9s %4s %s\n' duplicate baked "$spp" "$(score "duplicate-baked-$spp" duplicate "$O/edited/duplicate.safetensors" --renderer "$R" --spp $spp)"
  printf '%-14s %-9s %4s %s\n' duplicate instance "$spp" "$(score "duplicate-instance-$spp" duplicate "$O/edited/duplicate.ron" --renderer "$R" --spp $spp)"
  "$CNERF" render "$TABLE" "$TOY" "$TOY" --renderer "$R" --together --place "(scale: 1.0)" --place "(translate: (-0.3, -0.35, -0.16), scale: 0.6, pivot: (0.0, 0.0, 0.0))" --place "(translate: (0.0, -0.05, -0.16), scale: 0.6, pivot: (0.0, 0.0, 0.0))" --data "$O/data/duplicate" --spp $spp --out "$O/together/duplicate-$spp" > /dev/null
  printf '%-14s %-9s %4s %s\n' duplicate together "$spp" "$(score "duplicate-together-$spp" duplicate --images "$O/together/duplicate-$spp/together")"
done
# the rotation against the carried-shading truth (the same renders)
for spp in 1 4; do
  printf '%-14s %-9s %4s %s\n' rot37_carried baked "$spp" "$(score "rot37_carried-baked-$spp" insert_rot37_carried "$O/edited/insert_rot37.safetensors" --renderer "$R" --spp $spp)"
  printf '%-14s %-9s %4s %s\n' rot37_carried instance "$spp" "$(score "rot37_carried-instance-$spp" insert_rot37_carried "$O/edited/insert_rot37.ron" --renderer "$R" --spp $spp)"
  printf '%-14s %-9s %4s %s\n' rot37_carried together "$spp" "$(score "rot37_carried-together-$spp" insert_rot37_carried --images "$O/together/insert_rot37-$spp/together")"
done
