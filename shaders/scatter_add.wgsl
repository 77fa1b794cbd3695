// Gradient scatter into the volume, one invocation per live sample: the exact transpose of the
// trilinear gather (src/volume/grid.rs scatter_add): vgrad[corner_k, c] += w_k dfeat[c], through
// `grad_add` (native float atomics or a CAS loop, chosen when the module is composed), and marks the
// 8 corner vertices in `touched` for the sparse Adam. Summation order across samples follows the
// hardware (not bit-deterministic, unlike the CPU's slab-ordered scatter).

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> samples: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> dfeat: array<f32>;
@group(0) @binding(4) var<storage, read_write> touched: array<atomic<u32>>;

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = linear_id(wid, nwg, lid, WG);
    if (s >= P.n_items) {
        return;
    }
    let cell = trilinear_cell(samples[s].xyz, P.res);
    let base = vertex_index(P.res, cell.base);
    for (var k = 0u; k < 8u; k++) {
        let w = trilinear_weight(cell.frac, k);
        let v = base + vertex_index(P.res, corner_offset(k));
        atomicStore(&touched[v], 1u);
        for (var c = 0u; c < FEATURES; c++) {
            grad_add(v * FEATURES + c, w * dfeat[s * FEATURES + c]);
        }
    }
}
