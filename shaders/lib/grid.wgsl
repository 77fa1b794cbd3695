// Mirrors src/volume/grid.rs `gather_fixed`: trilinear read of the FEATURES = 16 channels (4 vec4s)
// from the binding `volume` (array<vec4<f32>>, channels-last, x fastest) at a grid-unit point,
// clamped into the grid. Corners in order, out = fma(w_k, V_k, out) as on the CPU.
fn gather(g: vec3<f32>, res: u32) -> array<vec4<f32>, 4> {
    let cell = trilinear_cell(g, res);
    let base = vertex_index(res, cell.base) * 4u;
    var out = array<vec4<f32>, 4>();
    for (var k = 0u; k < 8u; k++) {
        let w = vec4<f32>(trilinear_weight(cell.frac, k));
        let src = base + vertex_index(res, corner_offset(k)) * 4u;
        out[0] = fma(w, volume[src], out[0]);
        out[1] = fma(w, volume[src + 1u], out[1]);
        out[2] = fma(w, volume[src + 2u], out[2]);
        out[3] = fma(w, volume[src + 3u], out[3]);
    }
    return out;
}
