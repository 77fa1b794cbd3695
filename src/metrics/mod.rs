//! Image metrics (PSNR, SSIM) and error-against-run-time reports (CSV, JSON, plot).
//!
//! Metrics run on sRGB-encoded values clamped to [0, 1], as the NeRF papers report them.

mod evaluate;
mod plot;
mod report;
pub mod speed;

pub use evaluate::{changed_mask, psnr_masked, score_colour_fit, score_render, score_render_changed, score_view, Scoring, ViewScore, CHANGED_THRESHOLD};
pub use plot::plot_psnr_vs_time;
pub use report::{LogRow, RunLog};

/// Mean squared error over all channels of two encoded images.
pub fn mse(a: &[[f32; 3]], b: &[[f32; 3]]) -> f64 {
    assert_eq!(a.len(), b.len());
    let s: f64 = a.iter().zip(b).map(|(x, y)| (0..3).map(|k| ((x[k].clamp(0.0, 1.0) - y[k].clamp(0.0, 1.0)) as f64).powi(2)).sum::<f64>()).sum();
    s / (3 * a.len()) as f64
}

/// PSNR with data range 1: `-10 log10(mse)` (capped at 100 dB for identical images).
pub fn psnr_from_mse(mse: f64) -> f64 {
    if mse <= 1e-10 {
        100.0
    } else {
        -10.0 * mse.log10()
    }
}

pub fn psnr(a: &[[f32; 3]], b: &[[f32; 3]]) -> f64 {
    psnr_from_mse(mse(a, b))
}

/// SSIM (Wang et al. 2004) with an 11x11 Gaussian window (sigma 1.5), K1 = 0.01, K2 = 0.03, data
/// range 1, 'valid' filtering, averaged over channels.
pub fn ssim(a: &[[f32; 3]], b: &[[f32; 3]], width: usize, height: usize) -> f64 {
    const R: usize = 5;
    let g: Vec<f64> = (0..=2 * R).map(|i| (-((i as f64 - R as f64).powi(2)) / (2.0 * 1.5 * 1.5)).exp()).collect();
    let gs: f64 = g.iter().sum();
    let g: Vec<f64> = g.iter().map(|v| v / gs).collect();
    if width <= 2 * R || height <= 2 * R {
        return if mse(a, b) == 0.0 { 1.0 } else { 0.0 };
    }
    let (c1, c2) = (0.01f64.powi(2), 0.03f64.powi(2));
    let (ow, oh) = (width - 2 * R, height - 2 * R);
    let mut total = 0.0;
    for ch in 0..3 {
        let x: Vec<f64> = a.iter().map(|p| p[ch].clamp(0.0, 1.0) as f64).collect();
        let y: Vec<f64> = b.iter().map(|p| p[ch].clamp(0.0, 1.0) as f64).collect();
        // separable blur of x, y, xx, yy, xy: horizontal then vertical ('valid')
        let blur = |f: &dyn Fn(usize) -> f64| -> Vec<f64> {
            let mut hz = vec![0.0; ow * height];
            for j in 0..height {
                for i in 0..ow {
                    hz[j * ow + i] = (0..=2 * R).map(|k| g[k] * f(j * width + i + k)).sum();
                }
            }
            let mut out = vec![0.0; ow * oh];
            for j in 0..oh {
                for i in 0..ow {
                    out[j * ow + i] = (0..=2 * R).map(|k| g[k] * hz[(j + k) * ow + i]).sum();
                }
            }
            out
        };
        let mx = blur(&|i| x[i]);
        let my = blur(&|i| y[i]);
        let sxx = blur(&|i| x[i] * x[i]);
        let syy = blur(&|i| y[i] * y[i]);
        let sxy = blur(&|i| x[i] * y[i]);
        let mut s = 0.0;
        for i in 0..ow * oh {
            let (vx, vy, cxy) = (sxx[i] - mx[i] * mx[i], syy[i] - my[i] * my[i], sxy[i] - mx[i] * my[i]);
            s += ((2.0 * mx[i] * my[i] + c1) * (2.0 * cxy + c2)) / ((mx[i] * mx[i] + my[i] * my[i] + c1) * (vx + vy + c2));
        }
        total += s / (ow * oh) as f64;
    }
    total / 3.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn psnr_closed_form() {
        let a = vec![[0.5f32; 3]; 100];
        let b = vec![[0.6f32; 3]; 100];
        assert!((psnr(&a, &b) - 20.0).abs() < 1e-4);
        assert_eq!(psnr(&a, &a), 100.0);
    }

    #[test]
    fn ssim_properties() {
        let (w, h) = (32, 24);
        let a: Vec<[f32; 3]> = (0..w * h).map(|i| [((i * 37) % 101) as f32 / 100.0, (i % w) as f32 / w as f32, 0.5]).collect();
        assert!((ssim(&a, &a, w, h) - 1.0).abs() < 1e-9);
        let b: Vec<[f32; 3]> = a.iter().map(|p| [p[0] * 0.5 + 0.25, p[1], 0.5]).collect();
        let s = ssim(&a, &b, w, h);
        assert!(s < 0.95 && s > 0.3, "{s}");
        // a constant offset only moves the luminance term: l = (2 mu_x mu_y + c1) / (mu_x^2 + mu_y^2 + c1)
        let c = vec![[0.2f32; 3]; w * h];
        let d = vec![[0.4f32; 3]; w * h];
        let want = (2.0 * 0.2 * 0.4 + 1e-4) / (0.04 + 0.16 + 1e-4);
        assert!((ssim(&c, &d, w, h) - want).abs() < 1e-5);
    }
}
