//! sRGB transfer functions (IEC 61966-2-1) between linear and encoded values in [0, 1].

/// Encoded sRGB -> linear.
#[inline]
pub fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// d srgb_to_linear / dc.
#[inline]
pub fn srgb_to_linear_grad(c: f32) -> f32 {
    if c <= 0.04045 {
        1.0 / 12.92
    } else {
        2.4 / 1.055 * ((c + 0.055) / 1.055).powf(1.4)
    }
}

/// Linear -> encoded sRGB (input clamped to [0, 1]).
#[inline]
pub fn linear_to_srgb(c: f32) -> f32 {
    let c = c.clamp(0.0, 1.0);
    if c <= 0.0031308 {
        c * 12.92
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

/// d linear_to_srgb / dc for `c` in [0, 1] (0 outside, where the encoding clamps).
#[inline]
pub fn linear_to_srgb_grad(c: f32) -> f32 {
    if !(0.0..=1.0).contains(&c) {
        0.0
    } else if c <= 0.0031308 {
        12.92
    } else {
        1.055 / 2.4 * c.powf(1.0 / 2.4 - 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn round_trip() {
        for i in 0..=255 {
            let e = i as f32 / 255.0;
            assert!((linear_to_srgb(srgb_to_linear(e)) - e).abs() < 1e-5);
        }
        for c in [0.001f32, 0.2, 0.7] {
            let fd = (linear_to_srgb(c + 1e-4) - linear_to_srgb(c - 1e-4)) / 2e-4;
            assert!((fd - linear_to_srgb_grad(c)).abs() < 1e-2 * fd, "{c}");
        }
    }
}
