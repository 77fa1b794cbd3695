// Training compositing, one invocation per ray (mirrors src/render/composite.rs and the loss of
// src/train/step.rs): forward scan T_i = exp(-sum_{j<i} tau_j), w_i = T_i alpha_i over the ray's live
// samples; p = sum w_i c_i (on black); the display prediction D = blend(p, T_n, bg) (lib/blend.wgsl,
// P.blend); the loss against the display target (0 = MSE, 1 = Huber 0.1) and its gradient scaled by
// 1 / rays, taken back through the blend to (d_p, d_tn); then the backward by a reverse scan of
// suffix sums: dL/dtau_i = <d_p, T_{i+1} c_i - sum_{k>i} w_k c_k> - d_tn T_n,
// dL/dsigma_i = dL/dtau_i delta_i, dL/dc_i = d_p w_i; penalties on the weights add
// delta_i (T_{i+1} g_i - sum_{k>i} w_k g_k) with g_i their dL/dw_i, summed: a contracted volume's
// shell penalty lambda gate sum_i w_i [shell_i] (g = lambda gate [shell]; gate = f + (1 - f) T_sky^p
// with P.shell_sky_power p > 0 and floor f, T_sky the transmittance in front of the sky sample,
// else 1), and the distortion loss (P.distortion > 0, src/math/distortion.rs) on the weights of
// the samples at finite distance, and of the sky sample with no span of its own when P.dist_sky,
// s the path length through the grid over R - 1. Each sample's segment length and kind (inner,
// shell, sky) come from `seg` (march_fill). `grads[s]` holds (T_i, w_i) between the scans
// and (dsigma, drgb) after.
// ray_out[2r] = (p, opacity), ray_out[2r+1] = (loss, squared error / 3 summed, sum w t, T_n); with
// P.colour, the image's correction (targets[4r + 1 ..]) applies to the blended prediction, and
// ray_out[2n + 3r ..] receives its gradient (before the 1 / rays scaling). With P.opacity_weight
// v > 0 the loss adds v (opacity - a_gt)^2, a_gt the target's w (train::step::opacity_loss).

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> rays: array<Ray>;
@group(0) @binding(2) var<storage, read> targets: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> offsets: array<u32>;
@group(0) @binding(4) var<storage, read> samples: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> sig_rgb: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> grads: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read_write> ray_out: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read> seg: array<vec2<f32>>;

const HUBER_DELTA: f32 = 0.1;

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = linear_id(wid, nwg, lid, WG);
    if (r >= P.n_rays) {
        return;
    }
    let a = offsets[r];
    let b = offsets[r + 1u];
    let bg = rays[r].bg.xyz;
    var tau_sum = 0.0;
    var rgb = vec3<f32>(0.0);
    var depth = 0.0;
    // the distortion loss's path length s along the ray and its weight sums (the sky sample only with P.dist_sky)
    var path = 0.0;
    var w_tot = 0.0;
    var ws_tot = 0.0;
    var n_dist = 0u;
    // the transmittance in front of the sky sample (0 when the ray ends before it): the shell
    // penalty's gate
    var t_sky = 0.0;
    for (var s = a; s < b; s++) {
        let tr = transmittance(tau_sum);
        let tau = optical_depth(sig_rgb[s].x, seg[s].x);
        let w = tr * alpha_from_tau(tau);
        rgb = fma(vec3<f32>(w), sig_rgb[s].yzw, rgb);
        depth = fma(w, samples[s].w, depth);
        tau_sum = tau_sum + tau;
        if (s > a) {
            path = path + length(samples[s].xyz - samples[s - 1u].xyz) * P.dist_s_per_grid;
        }
        if (seg[s].y == 2.0) {
            t_sky = tr;
        }
        if (seg[s].y != 2.0 || P.dist_sky == 1u) {
            w_tot = w_tot + w;
            ws_tot = ws_tot + w * path;
            n_dist += 1u;
        }
        grads[s] = vec4<f32>(tr, w, path, 0.0);
    }
    // (the CPU leaves a ray with fewer than two such samples out of the loss)
    let dist_on = P.distortion > 0.0 && n_dist >= 2u;
    let tn = transmittance(tau_sum);
    let opacity = -expm1(-tau_sum);
    let blended = blend_premultiplied(P.blend, rgb, tn, opacity, bg);
    // the image's colour correction (P.colour: targets[4r + 1 ..] hold it)
    var corr: Colour;
    var pred = blended;
    if (P.colour == 1u) {
        corr = colour_from(targets[4u * r + 1u], targets[4u * r + 2u], targets[4u * r + 3u]);
        pred = correct_display(corr, blended);
    }
    // loss in display space
    // the display target, and in w the pixel's alpha (the opacity term's)
    let tgt = targets[select(r, 4u * r, P.colour == 1u)];
    let want = tgt.xyz;
    var loss = 0.0;
    var se = 0.0;
    var d_pred = vec3<f32>(0.0);
    for (var k = 0u; k < 3u; k++) {
        let e = pred[k] - want[k];
        se += e * e / 3.0;
        var lk = e * e;
        var dk = 2.0 * e;
        if (P.loss_kind == 1u && abs(e) > HUBER_DELTA) {
            lk = HUBER_DELTA * (2.0 * abs(e) - HUBER_DELTA);
            dk = 2.0 * HUBER_DELTA * sign(e);
        }
        loss += lk / 3.0;
        d_pred[k] = dk / 3.0;
    }
    // the opacity term v (a - a_gt)^2 (mirror: train::step::opacity_loss), its d/dT_n = -2 v (a - a_gt)
    var d_tn_opacity = 0.0;
    if (P.opacity_weight > 0.0) {
        let e = opacity - tgt.w;
        loss += P.opacity_weight * e * e;
        d_tn_opacity = -2.0 * P.opacity_weight * e * P.inv_rays;
    }
    if (P.colour == 1u) {
        // the correction's gradient (unscaled, as the CPU sums it before scaling by 1 / rays)
        let cb = correct_display_backward(corr, blended, d_pred);
        d_pred = cb.d_p;
        let base = 2u * P.n_rays + 3u * r;
        let g = cb.d_params;
        ray_out[base] = vec4<f32>(g[0], g[1], g[2], g[3]);
        ray_out[base + 1u] = vec4<f32>(g[4], g[5], g[6], g[7]);
        ray_out[base + 2u] = vec4<f32>(g[8], g[9], g[10], g[11]);
    }
    let back = blend_premultiplied_backward(P.blend, rgb, tn, opacity, bg, d_pred * P.inv_rays);
    let d_rgb = back.xyz;
    let d_tau_tn = -((back.w + d_tn_opacity) * tn);
    ray_out[2u * r] = vec4<f32>(rgb, opacity);
    ray_out[2u * r + 1u] = vec4<f32>(loss, se, depth, tn);
    // reverse scan
    var suffix = vec3<f32>(0.0);
    // the weight penalties' suffix sum_{k>i} w_k g_k (g_k = dL/dw_k of the shell penalty and the
    // distortion loss together)
    let penalties = P.shell_penalty > 0.0 || dist_on;
    var suffix_g = 0.0;
    // the shell penalty's sky gate f + (1 - f) T_sky^p (P.shell_sky_power 0: none)
    var gate = 1.0;
    if (P.shell_sky_power > 0.0) {
        gate = sky_gate(t_sky, P.shell_sky_power, P.shell_sky_floor);
    }
    var w_after = 0.0;
    var ws_after = 0.0;
    for (var s = b; s > a; s--) {
        let i = s - 1u;
        let tw = grads[i];
        let c = sig_rgb[i].yzw;
        let delta = seg[i].x;
        let tau = optical_depth(sig_rgb[i].x, delta);
        let t_next = tw.x * exp(-tau);
        var dtau = d_tau_tn;
        var dc = vec3<f32>(0.0);
        for (var k = 0u; k < 3u; k++) {
            dtau = dtau + d_rgb[k] * (t_next * c[k] - suffix[k]);
            dc[k] = d_rgb[k] * tw.y;
            suffix[k] = fma(tw.y, c[k], suffix[k]);
        }
        var dsigma = dtau * delta;
        if (penalties) {
            // the shell penalty lambda sum_i w_i [shell_i] (weight_penalty_backward)
            var g = select(0.0, P.shell_penalty * gate, seg[i].y == 1.0);
            if (dist_on && (seg[i].y != 2.0 || P.dist_sky == 1u)) {
                // the distortion loss (distortion_grad): dL/dw_i = 2 sum_j w_j |s_i - s_j| + 2/3 w_i ds,
                // from the sums before and after i
                let si = tw.z;
                let w_before = w_tot - w_after - tw.y;
                let ws_before = ws_tot - ws_after - tw.y * si;
                let spread = si * w_before - ws_before + ws_after - si * w_after;
                let ds = select(P.dist_ds, 0.0, seg[i].y == 2.0);
                g = g + P.distortion * (2.0 * spread + 2.0 / 3.0 * tw.y * ds);
                w_after = w_after + tw.y;
                ws_after = ws_after + tw.y * si;
            }
            // through the weights (weight_gradient_backward): d/dsigma_i = delta_i (T_{i+1} g_i - suffix)
            dsigma = dsigma + delta * (t_next * g - suffix_g);
            suffix_g = suffix_g + tw.y * g;
        }
        grads[i] = vec4<f32>(dsigma, dc);
    }
}
