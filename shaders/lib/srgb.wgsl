// Mirrors src/math/srgb.rs.
fn linear_to_srgb(c0: f32) -> f32 {
    let c = clamp(c0, 0.0, 1.0);
    if (c <= 0.0031308) {
        return c * 12.92;
    }
    return 1.055 * pow(c, 1.0 / 2.4) - 0.055;
}

fn linear_to_srgb_grad(c: f32) -> f32 {
    if (!(c >= 0.0 && c <= 1.0)) {
        return 0.0;
    }
    if (c <= 0.0031308) {
        return 12.92;
    }
    return 1.055 / 2.4 * pow(c, 1.0 / 2.4 - 1.0);
}

fn srgb_to_linear(c: f32) -> f32 {
    if (c <= 0.04045) {
        return c / 12.92;
    }
    return pow((c + 0.055) / 1.055, 2.4);
}

fn srgb_to_linear_grad(c: f32) -> f32 {
    if (c <= 0.04045) {
        return 1.0 / 12.92;
    }
    return 2.4 / 1.055 * pow((c + 0.055) / 1.055, 1.4);
}
