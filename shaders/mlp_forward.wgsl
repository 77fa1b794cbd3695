// Training forward, one invocation per live sample: gather, density head, colour head (the ray's
// SH bias recomputed per sample). Stores the activations a backward needs in the sample's record
// of `act` (ACT_* offsets, stride ACT_STRIDE) and (sigma, rgb) in `sig_rgb`.

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> weights: array<f32>;
@group(0) @binding(2) var<storage, read> volume: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> rays: array<Ray>;
@group(0) @binding(4) var<storage, read> offsets: array<u32>;
@group(0) @binding(5) var<storage, read> samples: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> act: array<f32>;
@group(0) @binding(7) var<storage, read_write> sig_rgb: array<vec4<f32>>;

// The ray whose sample range [offsets[r], offsets[r+1]) holds sample s (binary search).
fn ray_of_sample(s: u32) -> u32 {
    var lo = 0u;
    var hi = P.n_rays;
    while (hi - lo > 1u) {
        let mid = (lo + hi) / 2u;
        if (offsets[mid] <= s) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    return lo;
}

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    load_weights(lid, WG);
    let s = linear_id(wid, nwg, lid, WG);
    if (s >= P.n_items) {
        return;
    }
    let r = ray_of_sample(s);
    let sp = samples[s];
    let feat = gather(sp.xyz, P.res);
    let dens = density_forward(feat);
    let sh = sh_encode(rays[r].dir.xyz);
    let col = color_forward(dens.g, ray_bias(sh));
    let a = s * ACT_STRIDE;
    var f = feat;
    var h1 = dens.h1;
    var g = dens.g;
    var h3 = col.h3;
    var shv = sh;
    for (var c = 0u; c < FEATURES; c++) {
        act[a + ACT_FEAT + c] = f[c / 4u][c % 4u];
    }
    for (var c = 0u; c < HIDDEN; c++) {
        act[a + ACT_H1 + c] = h1[c / 4u][c % 4u];
    }
    for (var c = 0u; c < GEO; c++) {
        act[a + ACT_G + c] = g[c / 4u][c % 4u];
    }
    for (var c = 0u; c < SH_COEFFS; c++) {
        act[a + ACT_SH + c] = shv[c];
    }
    for (var c = 0u; c < COLOR_HIDDEN; c++) {
        act[a + ACT_H3 + c] = h3[c / 4u][c % 4u];
    }
    sig_rgb[s] = vec4<f32>(density_activation(dens.g[0].x), col.rgb);
}
