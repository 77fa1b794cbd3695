//! Per-ray compositing, forward and backward, in the stable form of `math::composite`.
//!
//! Forward runs in two parts because colour is evaluated only for samples that contribute:
//! [`scan_step`] advances the transmittance sample by sample while the ray is marched (until
//! `T < T_MIN`); [`composite_colors`] then sums colours of the live samples.
//! [`composite_backward`] recomputes suffix sums by a reverse scan: `d rgb / d tau_i = T_{i+1} c_i - sum_{k>i} w_k c_k`,
//! and `d T_n / d tau_i = -T_n` (through which the background and any blend act).

use crate::math::composite::{alpha_from_tau, optical_depth, transmittance, Composited, T_MIN};
use crate::math::Real;

/// One step of the scan: with `tau_sum` accumulated before this sample, return `(T_i, w_i, tau_i)`,
/// or `None` when the ray has terminated (`T_i < T_MIN`).
#[inline(always)]
pub fn scan_step<T: Real>(tau_sum: T, sigma: T, delta: T) -> Option<(T, T, T)> {
    scan_step_until(tau_sum, sigma, delta, T::c(T_MIN))
}

/// [`scan_step`] with the termination threshold `t_min` (0: march to the end).
#[inline(always)]
pub fn scan_step_until<T: Real>(tau_sum: T, sigma: T, delta: T, t_min: T) -> Option<(T, T, T)> {
    let tr = transmittance(tau_sum);
    if tr < t_min {
        return None;
    }
    let tau = optical_depth(sigma, delta);
    Some((tr, tr * alpha_from_tau(tau), tau))
}

/// `rgb = sum w_i c_i + T_n bg`, `depth = sum w_i t_i`, `opacity = 1 - T_n`.
#[inline]
pub fn composite_colors<T: Real>(weight: &[T], rgb: &[[T; 3]], t: &[T], tau_sum: T, bg: [T; 3]) -> Composited<T> {
    let mut out = Composited { rgb: [T::zero(); 3], opacity: T::zero(), depth: T::zero(), transmittance: T::zero() };
    for i in 0..weight.len() {
        for k in 0..3 {
            out.rgb[k] = weight[i].mul_add(rgb[i][k], out.rgb[k]);
        }
        out.depth = weight[i].mul_add(t[i], out.depth);
    }
    let tn = transmittance(tau_sum);
    for k in 0..3 {
        out.rgb[k] = tn.mul_add(bg[k], out.rgb[k]);
    }
    out.opacity = -(-tau_sum).exp_m1();
    out.transmittance = tn;
    out
}

/// Backward of the colour output: given `d_rgb = dL/d rgb_ray` (the premultiplied sum `sum w_i c_i`)
/// and `d_tn = dL/d T_n` (for `rgb = sum w_i c_i + T_n bg` alone, `d_tn = <d_rgb, bg>`), write
/// `dL/d sigma_i = delta_i (<d_rgb, T_{i+1} c_i - sum_{k>i} w_k c_k> - d_tn T_n)` and
/// `dL/d c_i = d_rgb w_i` for the live samples.
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn composite_backward<T: Real>(
    sigma: &[T],
    delta: &[T],
    trans: &[T],
    weight: &[T],
    rgb: &[[T; 3]],
    tn: T,
    d_tn: T,
    d_rgb: [T; 3],
    dsigma: &mut [T],
    drgb: &mut [[T; 3]],
) {
    let mut suffix = [T::zero(); 3];
    let d_tau_tn = -(d_tn * tn);
    for i in (0..sigma.len()).rev() {
        let tau = optical_depth(sigma[i], delta[i]);
        let t_next = trans[i] * (-tau).exp();
        let mut dtau = d_tau_tn;
        for k in 0..3 {
            dtau = dtau + d_rgb[k] * (t_next * rgb[i][k] - suffix[k]);
            drgb[i][k] = d_rgb[k] * weight[i];
            suffix[k] = weight[i].mul_add(rgb[i][k], suffix[k]);
        }
        dsigma[i] = dtau * delta[i];
    }
}

/// Adds `d(sum_i w_i g_i) / d sigma_j` into `dsigma` for per-sample values `g_i` (a loss's
/// `dL/dw_i`). With `w_i = T_i (1 - e^(-sigma_i delta_i))`,
/// `d/d sigma_j = delta_j (T_(j+1) g_j - sum_(i>j) w_i g_i)` (a suffix sum).
pub fn weight_gradient_backward<T: Real>(sigma: &[T], delta: &[T], trans: &[T], weight: &[T], g: impl Fn(usize) -> T, dsigma: &mut [T]) {
    let mut suffix = T::zero();
    for i in (0..sigma.len()).rev() {
        let gi = g(i);
        let t_next = trans[i] * (-optical_depth(sigma[i], delta[i])).exp();
        dsigma[i] = dsigma[i] + delta[i] * (t_next * gi - suffix);
        suffix = suffix + weight[i] * gi;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::composite::composite_reference;

    #[test]
    fn weight_penalty_gradient_matches_fd() {
        let sigma = [0.5f64, 2.0, 0.1, 3.0, 0.7];
        let delta = [0.1f64, 0.3, 0.2, 0.05, 0.4];
        let g = |i: usize| i == 1 || i == 3;
        let penalty = |s: &[f64]| -> f64 {
            let (mut t, mut sum) = (1.0, 0.0);
            for i in 0..s.len() {
                let a = 1.0 - (-s[i] * delta[i]).exp();
                if g(i) {
                    sum += t * a;
                }
                t *= 1.0 - a;
            }
            sum
        };
        let (mut trans, mut weight) = ([0.0; 5], [0.0; 5]);
        let mut t = 1.0;
        for i in 0..5 {
            trans[i] = t;
            let a = 1.0 - (-sigma[i] * delta[i]).exp();
            weight[i] = t * a;
            t *= 1.0 - a;
        }
        let mut ds = [0.0; 5];
        // a penalty 2 sum_i w_i [g_i]: weight_gradient_backward with g_i = 2 [g_i]
        weight_gradient_backward(&sigma, &delta, &trans, &weight, |i| if g(i) { 2.0 } else { 0.0 }, &mut ds);
        for j in 0..5 {
            let (mut a, mut b) = (sigma, sigma);
            a[j] += 1e-6;
            b[j] -= 1e-6;
            let fd = 2.0 * (penalty(&a) - penalty(&b)) / 2e-6;
            assert!((fd - ds[j]).abs() < 1e-6, "sigma[{j}]: fd {fd} vs {}", ds[j]);
        }
    }

    /// The distortion loss of the weights, chained to the densities by `weight_gradient_backward`,
    /// against central differences of the whole map `sigma -> w -> L` in f64.
    #[test]
    fn distortion_gradient_through_the_weights_matches_fd() {
        use crate::math::distortion::{distortion_grad, distortion_reference};
        let sigma = [0.5f64, 2.0, 0.1, 3.0, 0.7, 9.0];
        let delta = [0.1f64, 0.3, 0.2, 0.05, 0.4, 0.2];
        let s = [0.0f64, 0.1, 0.35, 0.4, 0.9, 1.6];
        let ds = [0.05f64, 0.05, 0.05, 0.02, 0.05, 0.0];
        let weights_of = |sg: &[f64]| -> (Vec<f64>, Vec<f64>) {
            let (mut t, mut trans, mut w) = (1.0, vec![], vec![]);
            for i in 0..sg.len() {
                let a = 1.0 - (-sg[i] * delta[i]).exp();
                trans.push(t);
                w.push(t * a);
                t *= 1.0 - a;
            }
            (trans, w)
        };
        let (trans, weight) = weights_of(&sigma);
        let mut g = [0.0; 6];
        distortion_grad(&weight, &s, &ds, &mut g);
        let mut dsig = [0.0; 6];
        weight_gradient_backward(&sigma, &delta, &trans, &weight, |i| 0.5 * g[i], &mut dsig);
        for j in 0..6 {
            let (mut a, mut b) = (sigma, sigma);
            a[j] += 1e-6;
            b[j] -= 1e-6;
            let fd = 0.5 * (distortion_reference(&weights_of(&a).1, &s, &ds) - distortion_reference(&weights_of(&b).1, &s, &ds)) / 2e-6;
            assert!((fd - dsig[j]).abs() < 1e-7, "sigma[{j}]: fd {fd} vs {}", dsig[j]);
        }
    }

/// Fill `trans[i] = T_i` and `weight[i] = w_i` for the live prefix; return its length and the
/// accumulated optical depth over it.
fn transmittance_scan<T: Real>(sigma: &[T], delta: &[T], trans: &mut [T], weight: &mut [T]) -> (usize, T) {
    let mut tau_sum = T::zero();
    for i in 0..sigma.len() {
        let Some((tr, w, tau)) = scan_step(tau_sum, sigma[i], delta[i]) else {
            return (i, tau_sum);
        };
        trans[i] = tr;
        weight[i] = w;
        tau_sum = tau_sum + tau;
    }
    (sigma.len(), tau_sum)
}


    fn fixture() -> (Vec<f64>, Vec<f64>, Vec<[f64; 3]>, Vec<f64>) {
        let sigma = vec![0.1, 3.0, 0.0, 7.5, 0.4, 20.0];
        let delta = vec![0.1, 0.2, 0.05, 0.1, 0.3, 0.1];
        let rgb = vec![[0.1, 0.9, 0.3], [0.5, 0.5, 0.5], [1.0, 0.0, 0.0], [0.2, 0.3, 0.4], [0.9, 0.9, 0.1], [0.0, 1.0, 1.0]];
        let t: Vec<f64> = delta.iter().scan(0.0, |s, d| {
            *s += d;
            Some(*s)
        }).collect();
        (sigma, delta, rgb, t)
    }

    fn forward(sigma: &[f64], delta: &[f64], rgb: &[[f64; 3]], t: &[f64], bg: [f64; 3]) -> Composited<f64> {
        let n = sigma.len();
        let (mut tr, mut w) = (vec![0.0; n], vec![0.0; n]);
        let (live, tau) = transmittance_scan(sigma, delta, &mut tr, &mut w);
        composite_colors(&w[..live], &rgb[..live], &t[..live], tau, bg)
    }

    #[test]
    fn matches_reference_and_fd() {
        let (sigma, delta, rgb, t) = fixture();
        let bg = [0.3, 0.6, 0.9];
        let c = forward(&sigma, &delta, &rgb, &t, bg);
        let r = composite_reference(&sigma, &rgb, &delta, &t, bg);
        for k in 0..3 {
            assert!((c.rgb[k] - r.rgb[k]).abs() < 1e-14);
        }
        assert!((c.depth - r.depth).abs() < 1e-14);
        let d_rgb = [0.7, -1.1, 0.4];
        let n = sigma.len();
        let (mut tr, mut w) = (vec![0.0; n], vec![0.0; n]);
        let (live, _) = transmittance_scan(&sigma, &delta, &mut tr, &mut w);
        assert_eq!(live, n);
        let (mut ds, mut dc) = (vec![0.0; n], vec![[0.0; 3]; n]);
        let d_tn = (0..3).map(|k| d_rgb[k] * bg[k]).sum::<f64>();
        composite_backward(&sigma, &delta, &tr, &w, &rgb, c.transmittance, d_tn, d_rgb, &mut ds, &mut dc);
        let l = |c: &Composited<f64>| (0..3).map(|k| d_rgb[k] * c.rgb[k]).sum::<f64>();
        for i in 0..n {
            let h = 1e-7;
            let mut sp = sigma.clone();
            sp[i] += h;
            let mut sm = sigma.clone();
            sm[i] -= h;
            let fd = (l(&forward(&sp, &delta, &rgb, &t, bg)) - l(&forward(&sm, &delta, &rgb, &t, bg))) / (2.0 * h);
            assert!((fd - ds[i]).abs() < 1e-7, "sigma[{i}]: {fd} vs {}", ds[i]);
            for k in 0..3 {
                let mut cp = rgb.clone();
                cp[i][k] += h;
                let mut cm = rgb.clone();
                cm[i][k] -= h;
                let fd = (l(&forward(&sigma, &delta, &cp, &t, bg)) - l(&forward(&sigma, &delta, &cm, &t, bg))) / (2.0 * h);
                assert!((fd - dc[i][k]).abs() < 1e-7);
            }
        }
    }

    #[test]
    fn opaque_wall_terminates_and_is_finite() {
        // huge densities: one step makes the ray opaque; everything after is dropped
        let sigma = vec![0.0f32, 1e30, 1e30, 5.0];
        let delta = vec![0.01f32; 4];
        let (mut tr, mut w) = (vec![0.0; 4], vec![0.0; 4]);
        let (live, tau) = transmittance_scan(&sigma, &delta, &mut tr, &mut w);
        assert_eq!(live, 2);
        let c = composite_colors(&w[..live], &[[0.0; 3], [1.0, 0.5, 0.25]], &[0.1, 0.2], tau, [1.0; 3]);
        assert_eq!(c.opacity, 1.0);
        assert_eq!(c.rgb, [1.0, 0.5, 0.25]);
        assert!((c.depth - 0.2).abs() < 1e-7);
        let (mut ds, mut dc) = (vec![0.0; 2], vec![[0.0; 3]; 2]);
        composite_backward(&sigma[..2], &delta[..2], &tr, &w, &[[0.0; 3], [1.0, 0.5, 0.25]], c.transmittance, 3.0, [1.0; 3], &mut ds, &mut dc);
        assert!(ds.iter().all(|v| v.is_finite()) && dc.iter().flatten().all(|v| v.is_finite()));
    }
}
