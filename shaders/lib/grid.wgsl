// Mirrors src/volume/grid.rs `gather_fixed`: trilinear read of the FEATURES channels (FEAT4 vec4s)
// from the binding `volume` (array<vec4<f32>>, channels-last, x fastest) at a grid-unit point,
// clamped into the grid. Corners in order, out = fma(w_k, V_k, out) as on the CPU.
fn gather(g: vec3<f32>, res: u32) -> Feature {
    let cell = trilinear_cell(g, res);
    let base = vertex_index(res, cell.base) * FEAT4;
    var out = Feature();
    for (var k = 0u; k < 8u; k++) {
        let w = vec4<f32>(trilinear_weight(cell.frac, k));
        let src = base + vertex_index(res, corner_offset(k)) * FEAT4;
        for (var q = 0u; q < FEAT4; q++) {
            out[q] = fma(w, volume[src + q], out[q]);
        }
    }
    return out;
}
