//! Per-image colour correction: an affine map in linear light between what the scene renders and
//! what one photograph recorded (its exposure and white balance).
//!
//! For a display (sRGB-encoded) colour `p`, with `lin` = [`srgb_to_linear`] per channel:
//! `correct(p) = linear_to_srgb(M lin(p) + b)`, `M` 3x3 and `b` 3, stored as 12 values
//! `[m00 m01 m02 m10 .. m22 b0 b1 b2]` (row-major `M`, then `b`). The identity is `M = I, b = 0`.
//! The encoding clamps to [0, 1] as a photo clips.

use super::srgb::{linear_to_srgb, linear_to_srgb_grad, srgb_to_linear, srgb_to_linear_grad};

/// Values of one correction.
pub const COLOUR_PARAMS: usize = 12;

/// The identity correction.
pub const COLOUR_IDENTITY: [f32; COLOUR_PARAMS] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];

/// `M lin + b` for the linear colour `lin`.
#[inline]
pub fn affine_linear(c: &[f32; COLOUR_PARAMS], lin: [f32; 3]) -> [f32; 3] {
    std::array::from_fn(|r| c[3 * r] * lin[0] + c[3 * r + 1] * lin[1] + c[3 * r + 2] * lin[2] + c[9 + r])
}

/// The corrected display colour of the display colour `p`.
#[inline]
pub fn correct_display(c: &[f32; COLOUR_PARAMS], p: [f32; 3]) -> [f32; 3] {
    affine_linear(c, p.map(srgb_to_linear)).map(linear_to_srgb)
}

/// Backward of [`correct_display`]: from `d_out = dL / d correct(p)`, returns `dL / dp` and adds
/// `dL / dc` into `d_params`.
#[inline]
pub fn correct_display_backward(c: &[f32; COLOUR_PARAMS], p: [f32; 3], d_out: [f32; 3], d_params: &mut [f32; COLOUR_PARAMS]) -> [f32; 3] {
    let lin = p.map(srgb_to_linear);
    let y = affine_linear(c, lin);
    let d_y: [f32; 3] = std::array::from_fn(|r| d_out[r] * linear_to_srgb_grad(y[r]));
    for r in 0..3 {
        for k in 0..3 {
            d_params[3 * r + k] += d_y[r] * lin[k];
        }
        d_params[9 + r] += d_y[r];
    }
    std::array::from_fn(|k| (0..3).map(|r| d_y[r] * c[3 * r + k]).sum::<f32>() * srgb_to_linear_grad(p[k]))
}

/// The least-squares correction taking `from` to `to` (both linear colours, pairwise), with a ridge
/// of weight `ridge` (per pixel) pulling towards the identity: per output channel `r`, the row
/// `(m_r, b_r)` minimising `sum_i (m_r . from_i + b_r - to_ir)^2 + ridge n |(m_r, b_r) - id_r|^2`,
/// from the 4x4 normal equations (solved in f64).
pub fn fit_affine(from: &[[f32; 3]], to: &[[f32; 3]], ridge: f64) -> [f32; COLOUR_PARAMS] {
    assert_eq!(from.len(), to.len());
    let n = from.len().max(1) as f64;
    let mut a = [[0.0f64; 4]; 4];
    let mut rhs = [[0.0f64; 3]; 4];
    for (x, y) in from.iter().zip(to) {
        let xv = [x[0] as f64, x[1] as f64, x[2] as f64, 1.0];
        for i in 0..4 {
            for j in 0..4 {
                a[i][j] += xv[i] * xv[j];
            }
            for r in 0..3 {
                rhs[i][r] += xv[i] * y[r] as f64;
            }
        }
    }
    let lam = ridge * n;
    let mut out = COLOUR_IDENTITY;
    for r in 0..3 {
        let mut m = a;
        let mut v: [f64; 4] = std::array::from_fn(|i| rhs[i][r]);
        for i in 0..4 {
            let id = if i == r { 1.0 } else { 0.0 };
            m[i][i] += lam;
            v[i] += lam * id;
        }
        if let Some(x) = solve4(m, v) {
            for k in 0..3 {
                out[3 * r + k] = x[k] as f32;
            }
            out[9 + r] = x[3] as f32;
        }
    }
    out
}

/// Gaussian elimination with partial pivoting; `None` for a singular system.
fn solve4(mut m: [[f64; 4]; 4], mut v: [f64; 4]) -> Option<[f64; 4]> {
    for c in 0..4 {
        let p = (c..4).max_by(|&i, &j| m[i][c].abs().total_cmp(&m[j][c].abs()))?;
        if m[p][c].abs() < 1e-300 {
            return None;
        }
        m.swap(c, p);
        v.swap(c, p);
        for i in c + 1..4 {
            let f = m[i][c] / m[c][c];
            for j in c..4 {
                m[i][j] -= f * m[c][j];
            }
            v[i] -= f * v[c];
        }
    }
    let mut x = [0.0; 4];
    for i in (0..4).rev() {
        x[i] = (v[i] - (i + 1..4).map(|j| m[i][j] * x[j]).sum::<f64>()) / m[i][i];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identity_keeps_colours_and_backward_matches_fd() {
        let p = [0.2f32, 0.55, 0.9];
        let q = correct_display(&COLOUR_IDENTITY, p);
        assert!((0..3).all(|k| (q[k] - p[k]).abs() < 1e-5), "{q:?}");
        let c = [1.1f32, 0.05, -0.02, 0.03, 0.9, 0.01, -0.04, 0.02, 0.8, 0.01, -0.005, 0.02];
        let u = [0.7f32, -0.4, 1.3];
        let loss = |c: &[f32; 12], p: [f32; 3]| -> f64 { (0..3).map(|k| (correct_display(c, p)[k] * u[k]) as f64).sum() };
        let mut dc = [0.0; 12];
        let dp = correct_display_backward(&c, p, u, &mut dc);
        let h = 1e-3;
        for k in 0..3 {
            let (mut a, mut b) = (p, p);
            a[k] += h;
            b[k] -= h;
            let fd = (loss(&c, a) - loss(&c, b)) / (2.0 * h as f64);
            assert!((fd - dp[k] as f64).abs() < 2e-3 * (1.0 + fd.abs()), "dp[{k}]: fd {fd} vs {}", dp[k]);
        }
        for i in 0..12 {
            let (mut a, mut b) = (c, c);
            a[i] += h;
            b[i] -= h;
            let fd = (loss(&a, p) - loss(&b, p)) / (2.0 * h as f64);
            assert!((fd - dc[i] as f64).abs() < 2e-3 * (1.0 + fd.abs()), "dc[{i}]: fd {fd} vs {}", dc[i]);
        }
    }

    #[test]
    fn fit_recovers_an_exact_affine_map() {
        let truth = [1.3f32, 0.1, 0.0, -0.05, 0.8, 0.02, 0.0, 0.0, 1.1, 0.02, 0.01, -0.01];
        let from: Vec<[f32; 3]> = (0..200).map(|i| [((i * 37) % 101) as f32 / 100.0, ((i * 53) % 97) as f32 / 96.0, ((i * 11) % 89) as f32 / 88.0]).collect();
        let to: Vec<[f32; 3]> = from.iter().map(|x| affine_linear(&truth, *x)).collect();
        let got = fit_affine(&from, &to, 0.0);
        assert!(got.iter().zip(&truth).all(|(a, b)| (a - b).abs() < 1e-4), "{got:?}");
        // a ridge pulls towards the identity; degenerate input (one colour) stays finite
        let pulled = fit_affine(&from, &to, 10.0);
        assert!((pulled[0] - 1.0).abs() < (truth[0] - 1.0).abs());
        let flat = fit_affine(&[[0.5; 3]; 10], &[[0.4; 3]; 10], 1e-4);
        assert!(flat.iter().all(|v| v.is_finite()));
        let lin = affine_linear(&flat, [0.5; 3]);
        assert!(lin.iter().all(|v| (v - 0.4).abs() < 1e-3), "{lin:?}");
    }
}
