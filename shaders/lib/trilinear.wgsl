// Mirrors src/math/trilinear.rs and the layout function of src/volume/grid.rs.

struct TriCell {
    base: vec3<u32>,
    frac: vec3<f32>,
}

// Base vertex (clamped to R-2) and fraction of a grid-unit point, clamped into the grid.
fn trilinear_cell(g: vec3<f32>, res: u32) -> TriCell {
    let hi = f32(res - 1u);
    let x = min(max(g, vec3<f32>(0.0)), vec3<f32>(hi));
    let b = min(vec3<u32>(floor(x)), vec3<u32>(res - 2u));
    return TriCell(b, x - vec3<f32>(b));
}

// Offset of corner k (bits x = 1, y = 2, z = 4) from the base vertex.
fn corner_offset(k: u32) -> vec3<u32> {
    return vec3<u32>(k & 1u, (k >> 1u) & 1u, (k >> 2u) & 1u);
}

// Weight of corner k: prod_a (bit_a ? f_a : 1 - f_a), multiplied in axis order x, y, z (no loop:
// see lib/mlp.wgsl on llvmpipe's loop budget).
fn trilinear_weight(f: vec3<f32>, k: u32) -> f32 {
    let wx = select(1.0 - f.x, f.x, (k & 1u) != 0u);
    let wy = select(1.0 - f.y, f.y, (k & 2u) != 0u);
    let wz = select(1.0 - f.z, f.z, (k & 4u) != 0u);
    return wx * wy * wz;
}

// Flat vertex index (x fastest): (z R + y) R + x. Multiply by the channel count for values.
fn vertex_index(res: u32, v: vec3<u32>) -> u32 {
    return (v.z * res + v.y) * res + v.x;
}
