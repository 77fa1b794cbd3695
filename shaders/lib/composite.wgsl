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
