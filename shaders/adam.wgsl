// Adam (mirrors src/train/adam.rs), one invocation per row of P.row_width values: renderer (dense,
// rows of 1) or volume (sparse: only rows with touched[row] != 0, as the CPU's lazy Adam; the
// gradient and the mark are cleared). Bias corrections come in P: lr_c1 = lr / (1 - b1^t),
// c2 = 1 / (1 - b2^t). m <- b1 m + (1-b1) g; v <- b2 v + (1-b2) g^2; p -= lr_c1 m / (sqrt(v c2) + eps).

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read_write> params: array<f32>;
@group(0) @binding(2) var<storage, read_write> m: array<f32>;
@group(0) @binding(3) var<storage, read_write> v: array<f32>;
@group(0) @binding(4) var<storage, read_write> grad: array<f32>;
@group(0) @binding(5) var<storage, read_write> touched: array<u32>;

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let row = linear_id(wid, nwg, lid, WG);
    if (row >= P.n_items) {
        return;
    }
    if (P.sparse != 0u) {
        if (touched[row] == 0u) {
            return;
        }
        touched[row] = 0u;
    }
    for (var j = 0u; j < P.row_width; j++) {
        let i = row * P.row_width + j;
        let g = grad[i];
        let mi = P.beta1 * m[i] + (1.0 - P.beta1) * g;
        let vi = P.beta2 * v[i] + (1.0 - P.beta2) * g * g;
        m[i] = mi;
        v[i] = vi;
        params[i] = params[i] - P.lr_c1 * mi / (sqrt(vi * P.c2) + P.eps);
        grad[i] = 0.0;
    }
}
