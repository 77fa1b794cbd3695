// Training backward, one invocation per live sample (mirrors MlpBatch::backward): from
// (dsigma, drgb) and the stored activations, the layer deltas dz4, dh3, dg, dh1 (stored in `act` for
// the weight-gradient kernels) and the feature gradient `dfeat` (for the volume scatter). Weights
// in workgroup memory (`WT4`, lib/mlp.wgsl); each input gradient is a dot product of a weight row
// with the layer's delta, in vec4s.

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> weights: array<f32>;
@group(0) @binding(2) var<storage, read> sig_rgb: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> grads: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> act: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read_write> dfeat: array<vec4<f32>>;

const STRIDE4: u32 = ACT_STRIDE / 4u;

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    load_weights(lid, WG);
    let s = linear_id(wid, nwg, lid, WG);
    if (s >= P.n_items) {
        return;
    }
    let a = s * STRIDE4;
    let gr = grads[s];
    let rgb = sig_rgb[s].yzw;
    // L4: rgb = sigmoid(z4)
    let dz4 = vec4<f32>(gr.y * sigmoid_grad_from_output(rgb.x), gr.z * sigmoid_grad_from_output(rgb.y), gr.w * sigmoid_grad_from_output(rgb.z), 0.0);
    act[a + ACT_DZ4 / 4u] = dz4;
    // dh3[o] = <W4[o], dz4> (W4's rows padded to vec4 at V_W4P), relu'
    var dh3: array<vec4<f32>, 16>;
    for (var j = 0u; j < 16u; j++) {
        let h3 = act[a + ACT_H3 / 4u + j];
        var d = vec4<f32>(dot(WT4[V_W4P + 4u * j], dz4), dot(WT4[V_W4P + 4u * j + 1u], dz4), dot(WT4[V_W4P + 4u * j + 2u], dz4), dot(WT4[V_W4P + 4u * j + 3u], dz4));
        d = d * select(vec4<f32>(0.0), vec4<f32>(1.0), h3 > vec4<f32>(0.0));
        dh3[j] = d;
        act[a + ACT_DH3 / 4u + j] = d;
    }
    // dg[q] = <W3g[q], dh3>, plus the density path on g[0]
    var dg: array<vec4<f32>, 4>;
    for (var i = 0u; i < 4u; i++) {
        var v = vec4<f32>(0.0);
        for (var c = 0u; c < 4u; c++) {
            let row = V_W3G + (4u * i + c) * 16u;
            var acc = 0.0;
            for (var j = 0u; j < 16u; j++) {
                acc += dot(WT4[row + j], dh3[j]);
            }
            v[c] = acc;
        }
        dg[i] = v;
    }
    let g0 = act[a + ACT_G / 4u].x;
    dg[0].x = dg[0].x + gr.x * density_activation_grad(g0);
    for (var i = 0u; i < 4u; i++) {
        act[a + ACT_DG / 4u + i] = dg[i];
    }
    // dh1[h] = <W2[h], dg>, relu'
    var dh1: array<vec4<f32>, 8>;
    for (var i = 0u; i < 8u; i++) {
        var v = vec4<f32>(0.0);
        for (var c = 0u; c < 4u; c++) {
            let row = V_W2 + (4u * i + c) * 4u;
            v[c] = dot(WT4[row], dg[0]) + dot(WT4[row + 1u], dg[1]) + dot(WT4[row + 2u], dg[2]) + dot(WT4[row + 3u], dg[3]);
        }
        let h1 = act[a + ACT_H1 / 4u + i];
        v = v * select(vec4<f32>(0.0), vec4<f32>(1.0), h1 > vec4<f32>(0.0));
        dh1[i] = v;
        act[a + ACT_DH1 / 4u + i] = v;
    }
    // dfeat[f] = <W1[f], dh1>
    for (var i = 0u; i < FEAT4; i++) {
        var v = vec4<f32>(0.0);
        for (var c = 0u; c < 4u; c++) {
            let row = V_W1 + (4u * i + c) * 8u;
            var acc = 0.0;
            for (var j = 0u; j < 8u; j++) {
                acc += dot(WT4[row + j], dh1[j]);
            }
            v[c] = acc;
        }
        dfeat[s * FEAT4 + i] = v;
    }
}
