// Mirrors src/renderer/mlp.rs (forward). The renderer's weights live in workgroup memory `WT4`
// as vec4s: the flat parameter Layout of src/renderer/mod.rs (input-major, every block starts on a
// multiple of 4) followed by W4 with its rows padded to vec4 (V_W4P). Loaded once per workgroup from
// the binding `weights`. Layers are written as 4x4 blocks (`mv`) with the inner loops unrolled:
// llvmpipe bounds the loop iterations of one invocation (about 65k over all nested loops), so the
// per-sample work inside a ray's march loop must be nearly loop-free. Sums therefore run in 4-wide
// blocks, not in the CPU's one-input-at-a-time fma order (differences at f32 rounding level).

var<workgroup> WT4: array<vec4<f32>, WT4_LEN>;

// Cooperative load; must be called in uniform control flow before any early return.
fn load_weights(lid: u32, wg: u32) {
    for (var i = lid; i < WT4_LEN; i += wg) {
        if (i < V_W4P) {
            var v = vec4<f32>(0.0);
            for (var c = 0u; c < 4u; c++) {
                if (4u * i + c < N_PARAMS) {
                    v[c] = weights[4u * i + c];
                }
            }
            WT4[i] = v;
        } else {
            let k = i - V_W4P;
            WT4[i] = vec4<f32>(weights[OFF_W4 + 3u * k], weights[OFF_W4 + 3u * k + 1u], weights[OFF_W4 + 3u * k + 2u], 0.0);
        }
    }
    workgroupBarrier();
}

// Flat parameter i (the Layout index) from workgroup memory.
fn wt(i: u32) -> f32 {
    return WT4[i / 4u][i % 4u];
}

// A 4x4 block times x: columns are the vec4s at base, base + stride, ... (4 input rows of a block
// of 4 outputs): sum_c WT4[base + c stride] x[c].
fn mv(base: u32, stride: u32, x: vec4<f32>) -> vec4<f32> {
    return mat4x4<f32>(WT4[base], WT4[base + stride], WT4[base + 2u * stride], WT4[base + 3u * stride]) * x;
}

struct DensityOut {
    h1: array<vec4<f32>, 8>,
    g: array<vec4<f32>, 4>,
}

// f -> h1 = relu(b1 + f W1) -> g = b2 + h1 W2; sigma = density_activation(g[0].x).
fn density_forward(f_in: Feature) -> DensityOut {
    var f = f_in;
    var h = array<vec4<f32>, 8>(WT4[V_B1 + 0u], WT4[V_B1 + 1u], WT4[V_B1 + 2u], WT4[V_B1 + 3u], WT4[V_B1 + 4u], WT4[V_B1 + 5u], WT4[V_B1 + 6u], WT4[V_B1 + 7u]);
    for (var i = 0u; i < FEAT4; i++) {
        let x = f[i];
        h[0] += mv(V_W1 + 32u * i + 0u, 8u, x);
        h[1] += mv(V_W1 + 32u * i + 1u, 8u, x);
        h[2] += mv(V_W1 + 32u * i + 2u, 8u, x);
        h[3] += mv(V_W1 + 32u * i + 3u, 8u, x);
        h[4] += mv(V_W1 + 32u * i + 4u, 8u, x);
        h[5] += mv(V_W1 + 32u * i + 5u, 8u, x);
        h[6] += mv(V_W1 + 32u * i + 6u, 8u, x);
        h[7] += mv(V_W1 + 32u * i + 7u, 8u, x);
    }
    h[0] = max(h[0], vec4<f32>(0.0));
    h[1] = max(h[1], vec4<f32>(0.0));
    h[2] = max(h[2], vec4<f32>(0.0));
    h[3] = max(h[3], vec4<f32>(0.0));
    h[4] = max(h[4], vec4<f32>(0.0));
    h[5] = max(h[5], vec4<f32>(0.0));
    h[6] = max(h[6], vec4<f32>(0.0));
    h[7] = max(h[7], vec4<f32>(0.0));
    var g = array<vec4<f32>, 4>(WT4[V_B2 + 0u], WT4[V_B2 + 1u], WT4[V_B2 + 2u], WT4[V_B2 + 3u]);
    for (var i = 0u; i < 8u; i++) {
        let x = h[i];
        g[0] += mv(V_W2 + 16u * i + 0u, 4u, x);
        g[1] += mv(V_W2 + 16u * i + 1u, 4u, x);
        g[2] += mv(V_W2 + 16u * i + 2u, 4u, x);
        g[3] += mv(V_W2 + 16u * i + 3u, 4u, x);
    }
    return DensityOut(h, g);
}

// Per-ray colour bias b3 + W3s^T sh (just b3 when the renderer is view-independent).
fn ray_bias(sh: array<f32, SH_COEFFS>) -> array<vec4<f32>, 16> {
    var b = array<vec4<f32>, 16>(WT4[V_B3 + 0u], WT4[V_B3 + 1u], WT4[V_B3 + 2u], WT4[V_B3 + 3u], WT4[V_B3 + 4u], WT4[V_B3 + 5u], WT4[V_B3 + 6u], WT4[V_B3 + 7u], WT4[V_B3 + 8u], WT4[V_B3 + 9u], WT4[V_B3 + 10u], WT4[V_B3 + 11u], WT4[V_B3 + 12u], WT4[V_B3 + 13u], WT4[V_B3 + 14u], WT4[V_B3 + 15u]);
    if (P.view_dependent != 0u) {
        var s = array<vec4<f32>, 4>(vec4<f32>(sh[0], sh[1], sh[2], sh[3]), vec4<f32>(sh[4], sh[5], sh[6], sh[7]), vec4<f32>(sh[8], sh[9], sh[10], sh[11]), vec4<f32>(sh[12], sh[13], sh[14], sh[15]));
        for (var i = 0u; i < 4u; i++) {
            let x = s[i];
            b[0] += mv(V_W3S + 64u * i + 0u, 16u, x);
            b[1] += mv(V_W3S + 64u * i + 1u, 16u, x);
            b[2] += mv(V_W3S + 64u * i + 2u, 16u, x);
            b[3] += mv(V_W3S + 64u * i + 3u, 16u, x);
            b[4] += mv(V_W3S + 64u * i + 4u, 16u, x);
            b[5] += mv(V_W3S + 64u * i + 5u, 16u, x);
            b[6] += mv(V_W3S + 64u * i + 6u, 16u, x);
            b[7] += mv(V_W3S + 64u * i + 7u, 16u, x);
            b[8] += mv(V_W3S + 64u * i + 8u, 16u, x);
            b[9] += mv(V_W3S + 64u * i + 9u, 16u, x);
            b[10] += mv(V_W3S + 64u * i + 10u, 16u, x);
            b[11] += mv(V_W3S + 64u * i + 11u, 16u, x);
            b[12] += mv(V_W3S + 64u * i + 12u, 16u, x);
            b[13] += mv(V_W3S + 64u * i + 13u, 16u, x);
            b[14] += mv(V_W3S + 64u * i + 14u, 16u, x);
            b[15] += mv(V_W3S + 64u * i + 15u, 16u, x);
        }
    }
    return b;
}

struct ColorOut {
    h3: array<vec4<f32>, 16>,
    rgb: vec3<f32>,
}

// [g, sh] -> h3 = relu(bias + g W3g) -> rgb = sigmoid(b4 + h3 W4).
fn color_forward(g_in: array<vec4<f32>, 4>, bias: array<vec4<f32>, 16>) -> ColorOut {
    var g = g_in;
    var h = bias;
    for (var i = 0u; i < 4u; i++) {
        let x = g[i];
        h[0] += mv(V_W3G + 64u * i + 0u, 16u, x);
        h[1] += mv(V_W3G + 64u * i + 1u, 16u, x);
        h[2] += mv(V_W3G + 64u * i + 2u, 16u, x);
        h[3] += mv(V_W3G + 64u * i + 3u, 16u, x);
        h[4] += mv(V_W3G + 64u * i + 4u, 16u, x);
        h[5] += mv(V_W3G + 64u * i + 5u, 16u, x);
        h[6] += mv(V_W3G + 64u * i + 6u, 16u, x);
        h[7] += mv(V_W3G + 64u * i + 7u, 16u, x);
        h[8] += mv(V_W3G + 64u * i + 8u, 16u, x);
        h[9] += mv(V_W3G + 64u * i + 9u, 16u, x);
        h[10] += mv(V_W3G + 64u * i + 10u, 16u, x);
        h[11] += mv(V_W3G + 64u * i + 11u, 16u, x);
        h[12] += mv(V_W3G + 64u * i + 12u, 16u, x);
        h[13] += mv(V_W3G + 64u * i + 13u, 16u, x);
        h[14] += mv(V_W3G + 64u * i + 14u, 16u, x);
        h[15] += mv(V_W3G + 64u * i + 15u, 16u, x);
    }
    h[0] = max(h[0], vec4<f32>(0.0));
    h[1] = max(h[1], vec4<f32>(0.0));
    h[2] = max(h[2], vec4<f32>(0.0));
    h[3] = max(h[3], vec4<f32>(0.0));
    h[4] = max(h[4], vec4<f32>(0.0));
    h[5] = max(h[5], vec4<f32>(0.0));
    h[6] = max(h[6], vec4<f32>(0.0));
    h[7] = max(h[7], vec4<f32>(0.0));
    h[8] = max(h[8], vec4<f32>(0.0));
    h[9] = max(h[9], vec4<f32>(0.0));
    h[10] = max(h[10], vec4<f32>(0.0));
    h[11] = max(h[11], vec4<f32>(0.0));
    h[12] = max(h[12], vec4<f32>(0.0));
    h[13] = max(h[13], vec4<f32>(0.0));
    h[14] = max(h[14], vec4<f32>(0.0));
    h[15] = max(h[15], vec4<f32>(0.0));
    var z = WT4[V_B4];
    for (var i = 0u; i < 4u; i++) {
        z += mv(V_W4P + 16u * i + 0u, 1u, h[4u * i + 0u]);
        z += mv(V_W4P + 16u * i + 4u, 1u, h[4u * i + 1u]);
        z += mv(V_W4P + 16u * i + 8u, 1u, h[4u * i + 2u]);
        z += mv(V_W4P + 16u * i + 12u, 1u, h[4u * i + 3u]);
    }
    return ColorOut(h, vec3<f32>(sigmoid(z.x), sigmoid(z.y), sigmoid(z.z)));
}
