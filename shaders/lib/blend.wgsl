// Mirrors src/math/blend.rs: a ray's premultiplied linear colour p (composited on black),
// transmittance tn and opacity a = 1 - tn, blended onto the display background bg.
// blend 0 (Srgb, the field's): D = enc(c) a + bg tn with c = clamp(p / a, 0, 1).
// blend 1 (Linear): D = enc(p + tn dec(bg)).

const STRAIGHT_OPACITY_FLOOR: f32 = 1e-12;

fn straight_colour(p: vec3<f32>, a: f32) -> vec3<f32> {
    if (a > STRAIGHT_OPACITY_FLOOR) {
        return clamp(p / a, vec3<f32>(0.0), vec3<f32>(1.0));
    }
    return vec3<f32>(0.0);
}

fn blend_premultiplied(blend: u32, p: vec3<f32>, tn: f32, a: f32, bg: vec3<f32>) -> vec3<f32> {
    var out = vec3<f32>(0.0);
    let c = straight_colour(p, a);
    for (var k = 0u; k < 3u; k++) {
        if (blend == 0u) {
            out[k] = linear_to_srgb(c[k]) * a + bg[k] * tn;
        } else {
            out[k] = linear_to_srgb(p[k] + tn * srgb_to_linear(bg[k]));
        }
    }
    return out;
}

// Backward of blend_premultiplied: from d = dL/dD, (dL/dp, dL/dtn) as vec4 (xyz, w).
fn blend_premultiplied_backward(blend: u32, p: vec3<f32>, tn: f32, a: f32, bg: vec3<f32>, d: vec3<f32>) -> vec4<f32> {
    var dp = vec3<f32>(0.0);
    var dtn = 0.0;
    let c = straight_colour(p, a);
    for (var k = 0u; k < 3u; k++) {
        if (blend == 0u) {
            let g = linear_to_srgb_grad(min(c[k], 1.0 - 1.1920929e-7));
            dp[k] = d[k] * g;
            dtn += d[k] * (bg[k] - linear_to_srgb(c[k]) + g * c[k]);
        } else {
            let b = srgb_to_linear(bg[k]);
            let g = linear_to_srgb_grad(p[k] + tn * b);
            dp[k] = d[k] * g;
            dtn += dp[k] * b;
        }
    }
    return vec4<f32>(dp, dtn);
}
