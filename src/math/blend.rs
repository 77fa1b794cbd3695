//! Alpha blending onto a background, in the two conventions a score can be taken in.
//!
//! A pixel is a straight-alpha pair: linear colour `c` (what the scene emits where it is opaque)
//! and alpha `a`. Models give it premultiplied, `p = sum w_i c_i` (linear, composited on black)
//! with transmittance `tn = 1 - a`. `bg` is the background's display (sRGB-encoded) value.
//!
//! - [`AlphaBlend::Srgb`] (the field's convention, the default): the stored sRGB values are blended,
//!   `D = enc(c) a + bg (1 - a)`. NeRF, nerfstudio and nerfacc score Blender data this way, and
//!   instant-ngp converts back to it to be comparable. For a model, `c = p / a`.
//! - [`AlphaBlend::Linear`]: blend in linear light, then encode, `D = enc(p + tn dec(bg))`
//!   (physically right, but gives other numbers; a named option, never silent).
//!
//! Worked example: `c = 0.2` (linear), `a = 0.5`, white background: Srgb gives
//! `enc(0.2) 0.5 + 0.5 = 0.7422`, Linear gives `enc(0.6) = 0.7977`. Where `a` is 0 or 1 the two agree.

use super::srgb::{linear_to_srgb, linear_to_srgb_grad, srgb_to_linear};

/// Which space straight alpha is blended onto the background in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
pub enum AlphaBlend {
    /// On the sRGB-encoded values: `enc(c) a + bg (1 - a)` (NeRF / nerfstudio / nerfacc).
    #[default]
    Srgb,
    /// In linear light, then encoded: `enc(c a + dec(bg) (1 - a))`.
    Linear,
}

impl AlphaBlend {
    /// The name used in files and tables (`srgb` / `linear`).
    pub fn name(self) -> &'static str {
        match self {
            AlphaBlend::Srgb => "srgb",
            AlphaBlend::Linear => "linear",
        }
    }
}

/// Opacity below which a premultiplied colour is taken as black when made straight (`p / a`).
pub const STRAIGHT_OPACITY_FLOOR: f32 = 1e-12;

/// Display value of a straight-alpha pixel (linear colour `c`, alpha `a`) on display background `bg`.
#[inline]
pub fn blend_straight(blend: AlphaBlend, c: [f32; 3], a: f32, bg: [f32; 3]) -> [f32; 3] {
    match blend {
        AlphaBlend::Srgb => std::array::from_fn(|k| linear_to_srgb(c[k]) * a + bg[k] * (1.0 - a)),
        AlphaBlend::Linear => std::array::from_fn(|k| linear_to_srgb(c[k] * a + srgb_to_linear(bg[k]) * (1.0 - a))),
    }
}

/// Straight colour `p / a` of a premultiplied one, clamped to [0, 1] (black where `a` is ~0).
#[inline]
fn straight(p: [f32; 3], a: f32) -> [f32; 3] {
    if a > STRAIGHT_OPACITY_FLOOR {
        std::array::from_fn(|k| (p[k] / a).clamp(0.0, 1.0))
    } else {
        [0.0; 3]
    }
}

/// Display value of a model's pixel: premultiplied linear `p`, transmittance `tn`, opacity
/// `a = 1 - tn` (passed apart because the caller has it from `-expm1(-tau)`, exact near 0).
#[inline]
pub fn blend_premultiplied(blend: AlphaBlend, p: [f32; 3], tn: f32, a: f32, bg: [f32; 3]) -> [f32; 3] {
    match blend {
        AlphaBlend::Srgb => {
            let c = straight(p, a);
            std::array::from_fn(|k| linear_to_srgb(c[k]) * a + bg[k] * tn)
        }
        AlphaBlend::Linear => std::array::from_fn(|k| linear_to_srgb(p[k] + tn * srgb_to_linear(bg[k]))),
    }
}

/// Backward of [`blend_premultiplied`]: from `d = dL/dD` return `(dL/dp, dL/dtn)` (the opacity
/// moves with `tn`: `da = -dtn`).
///
/// Srgb, with `c = p / a`: `dD/dp = enc'(c)`, `dD/dtn = bg - enc(c) + enc'(c) c`.
/// Linear, with `x = p + tn dec(bg)`: `dD/dp = enc'(x)`, `dD/dtn = enc'(x) dec(bg)`.
#[inline]
pub fn blend_premultiplied_backward(blend: AlphaBlend, p: [f32; 3], tn: f32, a: f32, bg: [f32; 3], d: [f32; 3]) -> ([f32; 3], f32) {
    let mut dp = [0.0; 3];
    let mut dtn = 0.0;
    match blend {
        AlphaBlend::Srgb => {
            let c = straight(p, a);
            for k in 0..3 {
                // the clamp in `straight` is a no-op for colours from the renderer's sigmoid; its
                // gradient is taken as 1 (straight-through), so a rounding overshoot keeps learning
                let g = linear_to_srgb_grad(c[k].min(1.0 - f32::EPSILON));
                dp[k] = d[k] * g;
                dtn += d[k] * (bg[k] - linear_to_srgb(c[k]) + g * c[k]);
            }
        }
        AlphaBlend::Linear => {
            for k in 0..3 {
                let b = srgb_to_linear(bg[k]);
                let g = linear_to_srgb_grad(p[k] + tn * b);
                dp[k] = d[k] * g;
                dtn += dp[k] * b;
            }
        }
    }
    (dp, dtn)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn worked_example_and_agreement_at_alpha_0_and_1() {
        let s = blend_straight(AlphaBlend::Srgb, [0.2; 3], 0.5, [1.0; 3]);
        let l = blend_straight(AlphaBlend::Linear, [0.2; 3], 0.5, [1.0; 3]);
        assert!((s[0] - (linear_to_srgb(0.2) * 0.5 + 0.5)).abs() < 1e-6 && (s[0] - 0.7422).abs() < 1e-3, "{s:?}");
        assert!((l[0] - linear_to_srgb(0.6)).abs() < 1e-6 && (l[0] - 0.7977).abs() < 1e-3, "{l:?}");
        for a in [0.0, 1.0] {
            for bg in [[1.0; 3], [0.0; 3], [0.3, 0.6, 0.9]] {
                let (x, y) = (blend_straight(AlphaBlend::Srgb, [0.1, 0.5, 0.9], a, bg), blend_straight(AlphaBlend::Linear, [0.1, 0.5, 0.9], a, bg));
                assert!((0..3).all(|k| (x[k] - y[k]).abs() < 1e-5), "a={a}: {x:?} vs {y:?}");
            }
        }
    }

    #[test]
    fn premultiplied_matches_straight() {
        for blend in [AlphaBlend::Srgb, AlphaBlend::Linear] {
            let (c, a, bg) = ([0.05, 0.4, 0.95], 0.3, [0.2, 1.0, 0.5]);
            let p = c.map(|v| v * a);
            let x = blend_premultiplied(blend, p, 1.0 - a, a, bg);
            let y = blend_straight(blend, c, a, bg);
            assert!((0..3).all(|k| (x[k] - y[k]).abs() < 1e-6), "{blend:?}: {x:?} vs {y:?}");
        }
        // a ray that saw nothing is the background, in both
        for blend in [AlphaBlend::Srgb, AlphaBlend::Linear] {
            let x = blend_premultiplied(blend, [0.0; 3], 1.0, 0.0, [0.25, 0.5, 1.0]);
            assert!((0..3).all(|k| (x[k] - [0.25, 0.5, 1.0][k]).abs() < 1e-6), "{x:?}");
        }
    }

    #[test]
    fn backward_matches_fd() {
        let d = [0.7f32, -1.3, 0.4];
        let l = |blend, p: [f32; 3], tn: f32, bg| -> f64 {
            let o = blend_premultiplied(blend, p, tn, 1.0 - tn, bg);
            (0..3).map(|k| (d[k] * o[k]) as f64).sum()
        };
        for blend in [AlphaBlend::Srgb, AlphaBlend::Linear] {
            for (c, a, bg) in [([0.2f32, 0.5, 0.9], 0.6f32, [1.0f32; 3]), ([0.01, 0.3, 0.7], 0.15, [0.3, 0.8, 0.1]), ([0.6, 0.02, 0.4], 0.95, [0.0; 3])] {
                let p = c.map(|v| v * a);
                let tn = 1.0 - a;
                let (dp, dtn) = blend_premultiplied_backward(blend, p, tn, a, bg, d);
                // small against p (0.0015 in the second case), so the central difference stays on
                // one side of the sRGB curve's linear segment
                let h = 2e-5;
                for k in 0..3 {
                    let (mut pp, mut pm) = (p, p);
                    pp[k] += h;
                    pm[k] -= h;
                    let fd = (l(blend, pp, tn, bg) - l(blend, pm, tn, bg)) / (2.0 * h as f64);
                    assert!((fd - dp[k] as f64).abs() < 2e-2 * (1.0 + fd.abs()), "{blend:?} dp[{k}]: fd {fd} vs {}", dp[k]);
                }
                let fd = (l(blend, p, tn + h, bg) - l(blend, p, tn - h, bg)) / (2.0 * h as f64);
                assert!((fd - dtn as f64).abs() < 2e-2 * (1.0 + fd.abs()), "{blend:?} dtn: fd {fd} vs {dtn}");
            }
        }
    }

    #[test]
    fn finite_at_zero_opacity() {
        for blend in [AlphaBlend::Srgb, AlphaBlend::Linear] {
            let (dp, dtn) = blend_premultiplied_backward(blend, [0.0; 3], 1.0, 0.0, [1.0; 3], [1.0; 3]);
            assert!(dp.iter().all(|v| v.is_finite()) && dtn.is_finite());
            let (dp, dtn) = blend_premultiplied_backward(blend, [1e-30; 3], 1.0, 1e-30, [1.0; 3], [1.0; 3]);
            assert!(dp.iter().all(|v| v.is_finite()) && dtn.is_finite());
        }
    }
}
