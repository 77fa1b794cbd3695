#!/usr/bin/env bash
# Speed of deformations (issue 16): a 128^3 region (the whole toy volume of bench/edit_deform.sh,
# 128^3 vertices over [-0.4, 0.4]^3) deformed into an Empty 192^3 volume over [-0.6, 0.6]^3 (the same
# voxel size), by each kind of deformation, with Replace and Over blends. Prints the operation's time
# as `cnerf edit` reports it (resampling; the plan's Jacobian check is timed separately by --check).
set -euo pipefail
cd "$(dirname "$0")/.."
CNERF=${CNERF:-target/release/cnerf}
O=out/deform/speed
mkdir -p "$O"
R=$(realpath out/deform/run/renderer.safetensors)
TOY=$(realpath out/deform/run/volumes/toy.safetensors)
lattice='Lattice(min: (-0.42, -0.42, -0.42), max: (0.42, 0.42, 0.42), points: (4, 4, 4), moves: [(at: (1, 1, 1), by: (0.05, 0.02, 0.0)), (at: (2, 1, 2), by: (0.0, 0.06, 0.03)), (at: (1, 2, 2), by: (-0.04, 0.0, 0.05)), (at: (2, 2, 1), by: (0.03, -0.03, 0.0))])'
cases=(
  "affine|Affine(matrix: ((1.3, 0.1, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 0.9)))"
  "twist|Twist(axis: (0.0, 0.0, 1.0), degrees_per_unit: 90.0)"
  "bend|Bend(axis: (0.0, 0.0, 1.0), toward: (1.0, 0.0, 0.0), pivot: (0.0, 0.0, -0.4), degrees: 45.0, length: 0.8)"
  "taper|Taper(axis: (0.0, 0.0, 1.0), rate: -0.5)"
  "lattice|$lattice"
  "chain|Chain([Twist(axis: (0.0, 0.0, 1.0), degrees_per_unit: 60.0), $lattice])"
)
printf '%-8s %-8s %10s %10s  %s\n' case blend "plan (s)" "op (s)" "vertices / Newton"
for c in "${cases[@]}"; do
  name=${c%%|*}; d=${c#*|}
  for blend in Replace Over; do
    cat > "$O/$name-$blend.ron" <<RON
Edit(
    renderer: "$R",
    inputs: { "toy": File("$TOY"), "canvas": Empty(resolution: 192, min: (-0.6, -0.6, -0.6), max: (0.6, 0.6, 0.6)) },
    operations: [ Insert(from: "toy", region: All, into: "canvas", transform: (deform: $d), blend: $blend) ],
    outputs: [(volume: "canvas", file: "$(realpath "$O")/$name-$blend.safetensors")],
)
RON
    plan=$( { /usr/bin/time -f "%e" "$CNERF" edit "$O/$name-$blend.ron" --check > /dev/null; } 2>&1 | tail -1)
    line=$("$CNERF" edit "$O/$name-$blend.ron" | grep '^operations\[0\]')
    op=$(echo "$line" | sed -E 's/.* in ([0-9.]+) s.*/\1/')
    printf '%-8s %-8s %10s %10s  %s\n' "$name" "$blend" "$plan" "$op" "$(echo "$line" | sed -E 's/operations\[0\] Insert +//')"
  done
done
