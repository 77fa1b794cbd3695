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
        let col = color_forward(dens.g, bias);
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
