// Mirrors src/math/activation.rs.

// sigma = exp(min(x, DENSITY_X_MAX)).
fn density_activation(x: f32) -> f32 {
    return exp(min(x, DENSITY_X_MAX));
}

// d sigma / dx, clamped: exp(min(x, DENSITY_X_MAX)) (straight-through beyond the clamp).
fn density_activation_grad(x: f32) -> f32 {
    return exp(min(x, DENSITY_X_MAX));
}

// Logistic sigmoid, stable for any finite input.
fn sigmoid(x: f32) -> f32 {
    if (x >= 0.0) {
        return 1.0 / (1.0 + exp(-x));
    }
    let e = exp(x);
    return e / (1.0 + e);
}

fn sigmoid_grad_from_output(s: f32) -> f32 {
    return s * (1.0 - s);
}

fn relu(x: f32) -> f32 {
    return max(x, 0.0);
}

fn relu_grad_from_output(y: f32) -> f32 {
    return select(0.0, 1.0, y > 0.0);
}
