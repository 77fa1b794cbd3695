// Trilinear resampling (align-corners, src/volume/grid.rs resample), one invocation per vertex of
// the new grid: new vertex x' reads the old grid (binding `volume`, P.res) at x' * P.upsample_scale,
// scale = (res - 1) / (new_res - 1). Also used for Adam's moments when they are carried.

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> volume: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> dst: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_id(wid, nwg, lid, WG);
    let n = P.new_res;
    if (i >= n * n * n) {
        return;
    }
    let x = i % n;
    let y = (i / n) % n;
    let z = i / (n * n);
    let g = vec3<f32>(f32(x) * P.upsample_scale, f32(y) * P.upsample_scale, f32(z) * P.upsample_scale);
    let f = gather(g, P.res);
    for (var c = 0u; c < FEAT4; c++) {
        dst[i * FEAT4 + c] = f[c];
    }
}
