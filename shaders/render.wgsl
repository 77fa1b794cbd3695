// Render kernel: one invocation per ray. March with occupancy skipping (a contracted volume: the
// shell, the inner box, the shell and the sky sample, each sample with its own segment length),
// trilinear gather, the whole MLP per sample, front-to-back compositing with the stable formulas (alpha = -expm1(-tau),
// transmittance from the running optical depth, stop at T < T_MIN), mirroring
// src/render/pipeline.rs ChunkWork::forward + composite_colors.
// Output per ray: out[2r] = (rgb on the ray's bg, opacity), out[2r+1] = (sum w t, live samples, T_n,
// cut) with cut = 1 when the loop ended before the ray did (an adapter's loop limit: the host fails).

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> weights: array<f32>;
@group(0) @binding(2) var<storage, read> volume: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> occ_fine: array<u32>;
@group(0) @binding(4) var<storage, read> occ_coarse: array<u32>;
@group(0) @binding(5) var<storage, read> rays: array<Ray>;
@group(0) @binding(6) var<storage, read_write> out: array<vec4<f32>>;
// view frames per vertex (P.frames = 1; else one placeholder): mirror of GridView::frames
@group(0) @binding(7) var<storage, read> frames: array<vec4<f32>>;

// Mirrors GridView::frame_at + math::frame::blend_frames: the 8 corners' frames, each turned into
// the first one's hemisphere, blended trilinearly (not normalised); (0, 0, 0, 1) where every corner
// is the identity.
fn gather_frame(g: vec3<f32>, res: u32) -> vec4<f32> {
    let cell = trilinear_cell(g, res);
    let base = vertex_index(res, cell.base);
    let q0 = frames[base];
    var out = vec4<f32>(0.0);
    var turned = false;
    for (var k = 0u; k < 8u; k++) {
        let q = frames[base + vertex_index(res, corner_offset(k))];
        turned = turned || any(q.xyz != vec3<f32>(0.0));
        let w = trilinear_weight(cell.frac, k);
        out = fma(vec4<f32>(select(w, -w, dot(q0, q) < 0.0)), q, out);
    }
    if (!turned) {
        return vec4<f32>(0.0, 0.0, 0.0, 1.0);
    }
    return out;
}

// Mirrors math::frame::rotate_by_frame: d turned by the normalised quaternion q (x, y, z, w).
fn rotate_by_frame(q_in: vec4<f32>, d: vec3<f32>) -> vec3<f32> {
    let q = normalize(q_in);
    let t = 2.0 * cross(q.xyz, d);
    return d + q.w * t + cross(q.xyz, t);
}

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    load_weights(lid, WG);
    let r = linear_id(wid, nwg, lid, WG);
    if (r >= P.n_rays) {
        return;
    }
    let ray = rays[r];
    let o = ray.origin.xyz;
    let d = ray.dir.xyz;
    var st = march_start(o, d, ray.origin.w);
    let bias = ray_bias(sh_encode(d));
    var tau_sum = 0.0;
    var rgb = vec3<f32>(0.0);
    var depth = 0.0;
    var n = 0u;
    loop {
        let tr = transmittance(tau_sum);
        if (tr < T_MIN) {
            break;
        }
        if (!march_next(&st, o, d)) {
            break;
        }
        let feat = gather(st.p_grid, P.res);
        let dens = density_forward(feat);
        let sigma = density_activation(dens.g[0].x);
        let tau = optical_depth(sigma, st.delta);
        let w = tr * alpha_from_tau(tau);
        var b = bias;
        if (P.frames != 0u) {
            let q = gather_frame(st.p_grid, P.res);
            if (any(q.xyz != vec3<f32>(0.0))) {
                // a turned sample reads the colour head through its own direction
                b = ray_bias(sh_encode(rotate_by_frame(q, d)));
            }
        }
        let col = color_forward(dens.g, b);
        rgb = fma(vec3<f32>(w), col.rgb, rgb);
        depth = fma(w, st.t, depth);
        tau_sum = tau_sum + tau;
        n += 1u;
    }
    let tn = transmittance(tau_sum);
    let cut = !st.done && tn >= T_MIN;
    rgb = fma(vec3<f32>(tn), ray.bg.xyz, rgb);
    out[2u * r] = vec4<f32>(rgb, -expm1(-tau_sum));
    out[2u * r + 1u] = vec4<f32>(depth, f32(n), tn, select(0.0, 1.0, cut));
}
