// Mirrors src/math/composite.rs (and the per-step scan of src/render/composite.rs).

// e^x - 1 without cancellation near 0: a degree-6 Taylor polynomial for |x| < 0.1 (truncation below
// 2e-10 relative), exp(x) - 1 elsewhere (relative error ~ 1.3e-6 at |x| = 0.1, less beyond).
fn expm1(x: f32) -> f32 {
    if (abs(x) < 0.1) {
        return x * (1.0 + x * (0.5 + x * (1.0 / 6.0 + x * (1.0 / 24.0 + x * (1.0 / 120.0 + x * (1.0 / 720.0))))));
    }
    return exp(x) - 1.0;
}

// tau = sigma * delta.
fn optical_depth(sigma: f32, delta: f32) -> f32 {
    return sigma * delta;
}

// alpha = -expm1(-tau) (exact for small tau).
fn alpha_from_tau(tau: f32) -> f32 {
    return -expm1(-tau);
}

// T = exp(-tau_sum).
fn transmittance(tau_sum: f32) -> f32 {
    return exp(-tau_sum);
}

// The shell penalty's gate on one ray (mirror: math::composite::sky_gate): f + (1 - f) T_sky^p,
// T_sky the transmittance in front of its sky sample (0 when the ray ends before it), p > 0.
fn sky_gate(t_sky: f32, power: f32, floor: f32) -> f32 {
    return floor + (1.0 - floor) * select(0.0, pow(t_sky, power), t_sky > 0.0);
}
