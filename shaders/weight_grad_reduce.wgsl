// Weight gradients, step 2: grad[p] = sum over tiles in order of partial[tile * N_PARAMS + p]
// (added to grad[p] when P.accumulate != 0). Deterministic: no atomics, fixed order.

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> partial: array<f32>;
@group(0) @binding(2) var<storage, read_write> grad: array<f32>;

@compute @workgroup_size(REDUCE_WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let p = linear_id(wid, nwg, lid, REDUCE_WG);
    if (p >= N_PARAMS) {
        return;
    }
    var acc = 0.0;
    for (var t = 0u; t < P.n_tiles; t++) {
        acc += partial[t * N_PARAMS + p];
    }
    if (P.accumulate != 0u) {
        grad[p] = grad[p] + acc;
    } else {
        grad[p] = acc;
    }
}
