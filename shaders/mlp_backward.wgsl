// Training backward, one invocation per live sample (mirrors MlpBatch::backward): from
// (dsigma, drgb) and the stored activations, the layer deltas dz4, dh3, dg, dh1 (stored in `act` for
// the weight-gradient kernels) and the feature gradient `dfeat` (for the volume scatter). Weights
// in workgroup memory.

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> weights: array<f32>;
@group(0) @binding(2) var<storage, read> sig_rgb: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> grads: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> act: array<f32>;
@group(0) @binding(5) var<storage, read_write> dfeat: array<f32>;

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    load_weights(lid, WG);
    let s = linear_id(wid, nwg, lid, WG);
    if (s >= P.n_items) {
        return;
    }
    let a = s * ACT_STRIDE;
    let gr = grads[s];
    let rgb = sig_rgb[s].yzw;
    // L4: rgb = sigmoid(z4)
    var dz4 = vec3<f32>(0.0);
    for (var k = 0u; k < 3u; k++) {
        dz4[k] = gr[1u + k] * sigmoid_grad_from_output(rgb[k]);
        act[a + ACT_DZ4 + k] = dz4[k];
    }
    // dh3 = W4 dz4, relu'
    var dh3: array<f32, COLOR_HIDDEN>;
    for (var o = 0u; o < COLOR_HIDDEN; o++) {
        var acc = 0.0;
        for (var k = 0u; k < 3u; k++) {
            acc = fma(dz4[k], wt(OFF_W4 + o * 3u + k), acc);
        }
        dh3[o] = acc * relu_grad_from_output(act[a + ACT_H3 + o]);
        act[a + ACT_DH3 + o] = dh3[o];
    }
    // dg = W3g dh3, plus the density path on g[0]
    var dg: array<f32, GEO>;
    for (var q = 0u; q < GEO; q++) {
        var acc = 0.0;
        for (var o = 0u; o < COLOR_HIDDEN; o++) {
            acc = fma(dh3[o], wt(OFF_W3G + q * COLOR_HIDDEN + o), acc);
        }
        dg[q] = acc;
    }
    dg[0] = dg[0] + gr.x * density_activation_grad(act[a + ACT_G]);
    for (var q = 0u; q < GEO; q++) {
        act[a + ACT_DG + q] = dg[q];
    }
    // dh1 = W2 dg, relu'
    var dh1: array<f32, HIDDEN>;
    for (var h = 0u; h < HIDDEN; h++) {
        var acc = 0.0;
        for (var q = 0u; q < GEO; q++) {
            acc = fma(dg[q], wt(OFF_W2 + h * GEO + q), acc);
        }
        dh1[h] = acc * relu_grad_from_output(act[a + ACT_H1 + h]);
        act[a + ACT_DH1 + h] = dh1[h];
    }
    // dfeat = W1 dh1
    for (var f = 0u; f < FEATURES; f++) {
        var acc = 0.0;
        for (var h = 0u; h < HIDDEN; h++) {
            acc = fma(dh1[h], wt(OFF_W1 + f * HIDDEN + h), acc);
        }
        dfeat[s * FEATURES + f] = acc;
    }
}
