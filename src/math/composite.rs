//! Volume-rendering compositing, per DESIGN.md numerics.
//!
//! For samples `i = 0..n` along a ray with density `sigma_i` and step `delta_i`:
//! `tau_i = sigma_i delta_i`, `alpha_i = -expm1(-tau_i)`, `T_i = exp(-sum_{j<i} tau_j)` (running sum in
//! log space), `w_i = T_i alpha_i`, `rgb = sum w_i c_i + T_n bg`, `opacity = 1 - T_n`,
//! `depth = sum w_i t_i`. Worked example: one sample with `sigma = ln 2`, `delta = 1` gives
//! `alpha = 0.5`, `T_1 = 0.5`, so on a black background `rgb = 0.5 c`.

use super::Real;

/// Early ray termination threshold on transmittance (the field's convention).
pub const T_MIN: f64 = 1e-4;

/// Optical depth of one sample: `tau = sigma * delta`.
#[inline(always)]
pub fn optical_depth<T: Real>(sigma: T, delta: T) -> T {
    sigma * delta
}

/// `alpha = 1 - exp(-tau)` computed as `-expm1(-tau)` (exact for small tau).
#[inline(always)]
pub fn alpha_from_tau<T: Real>(tau: T) -> T {
    -(-tau).exp_m1()
}

/// The optical depth that gives opacity `alpha` in [0, 1): `tau = -ln(1 - alpha)`, computed as
/// `-ln_1p(-alpha)` (the inverse of [`alpha_from_tau`], exact for small alpha).
#[inline(always)]
pub fn tau_from_alpha<T: Real>(alpha: T) -> T {
    -(-alpha).ln_1p()
}

/// Transmittance from the accumulated optical depth: `T = exp(-tau_sum)`.
#[inline(always)]
pub fn transmittance<T: Real>(tau_sum: T) -> T {
    (-tau_sum).exp()
}

/// The shell penalty's gate on one ray (contracted volumes): `f + (1 - f) T_sky^p`, `T_sky` the
/// transmittance in front of its sky sample (0 when the ray ends before it), `p > 0` the power and
/// `f` the floor. 1 for a ray that reaches the sky unhindered, `f` for one that ends on a surface.
#[inline(always)]
pub fn sky_gate<T: Real>(t_sky: T, power: T, floor: T) -> T {
    let reach = if t_sky > T::zero() { t_sky.powf(power) } else { T::zero() };
    floor + (T::one() - floor) * reach
}

/// Result of compositing one ray.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Composited<T> {
    pub rgb: [T; 3],
    /// `1 - T_n`.
    pub opacity: T,
    /// `sum w_i t_i` (not normalised by opacity).
    pub depth: T,
    /// Final transmittance `T_n`.
    pub transmittance: T,
}

/// Reference compositing over full sample arrays (`t` is the sample distance along the ray).
/// Kernels must agree with this. Stops accumulating once `T < T_MIN` (those samples get zero weight).
pub fn composite_reference<T: Real>(sigma: &[T], rgb: &[[T; 3]], delta: &[T], t: &[T], bg: [T; 3]) -> Composited<T> {
    let mut tau_sum = T::zero();
    let mut out = Composited { rgb: [T::zero(); 3], opacity: T::zero(), depth: T::zero(), transmittance: T::one() };
    for i in 0..sigma.len() {
        let trans = transmittance(tau_sum);
        if trans < T::c(T_MIN) {
            break;
        }
        let tau = optical_depth(sigma[i], delta[i]);
        let w = trans * alpha_from_tau(tau);
        for k in 0..3 {
            out.rgb[k] = out.rgb[k] + w * rgb[i][k];
        }
        out.depth = out.depth + w * t[i];
        tau_sum = tau_sum + tau;
    }
    let tn = transmittance(tau_sum);
    for k in 0..3 {
        out.rgb[k] = out.rgb[k] + tn * bg[k];
    }
    out.opacity = -(-tau_sum).exp_m1();
    out.transmittance = tn;
    out
}

/// Compositing from per-sample opacities `alpha_i` and colours `c_i`, leaving out the samples
/// `skip` names: `p = sum_{i kept} T_i alpha_i c_i`, `T_i = prod_{j < i, j kept} (1 - alpha_j)`;
/// returns `(p, T_n)` (no background, no early termination). With nothing skipped it is
/// [`composite_reference`] on `tau_i = -ln(1 - alpha_i)` without `T_MIN`.
pub fn composite_alpha_without<T: Real>(alpha: &[T], rgb: &[[T; 3]], skip: impl Fn(usize) -> bool) -> ([T; 3], T) {
    let (mut p, mut t) = ([T::zero(); 3], T::one());
    for i in 0..alpha.len() {
        if skip(i) {
            continue;
        }
        let w = t * alpha[i];
        for k in 0..3 {
            p[k] = w.mul_add(rgb[i][k], p[k]);
        }
        t = t * (T::one() - alpha[i]);
    }
    (p, t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sky_gate_runs_from_its_floor_to_one() {
        // a ray that ends before the sky keeps the floor; one that reaches it unhindered, 1
        assert_eq!(sky_gate(0.0f64, 8.0, 0.1), 0.1);
        assert_eq!(sky_gate(1.0f64, 8.0, 0.1), 1.0);
        // in between: f + (1 - f) T^p, here 0.1 + 0.9 * 0.5^2
        assert!((sky_gate(0.5f64, 2.0, 0.1) - 0.325).abs() < 1e-15);
    }

    #[test]
    fn compositing_without_samples_matches_the_formula_and_the_reference() {
        // two samples: alpha 0.5 red, alpha 0.5 green
        let alpha = [0.5, 0.5];
        let rgb = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let (p, t) = composite_alpha_without(&alpha, &rgb, |_| false);
        assert_eq!((p, t), ([0.5, 0.25, 0.0], 0.25));
        let (p, t) = composite_alpha_without(&alpha, &rgb, |k| k == 0);
        assert_eq!((p, t), ([0.0, 0.5, 0.0], 0.5));
        // nothing skipped: the reference compositing of the same optical depths
        let a = [0.3f64, 0.9, 0.05, 0.6];
        let c = [[0.2, 0.4, 0.6], [0.9, 0.1, 0.3], [0.5, 0.5, 0.5], [1.0, 0.0, 0.7]];
        let tau: Vec<f64> = a.iter().map(|&x| tau_from_alpha(x)).collect();
        let r = composite_reference(&tau, &c, &[1.0; 4], &[0.0; 4], [0.0; 3]);
        let (p, t) = composite_alpha_without(&a, &c, |_| false);
        assert!((t - r.transmittance).abs() < 1e-12 && (0..3).all(|k| (p[k] - r.rgb[k]).abs() < 1e-12));
    }

    #[test]
    fn tau_from_alpha_inverts_alpha_from_tau() {
        assert!((tau_from_alpha(0.5f64) - std::f64::consts::LN_2).abs() < 1e-15);
        assert_eq!(tau_from_alpha(0.0f64), 0.0);
        for tau in [1e-9f64, 1e-3, 0.1, 1.0, 10.0] {
            assert!((tau_from_alpha(alpha_from_tau(tau)) - tau).abs() < 1e-12 * tau.max(1.0) + 1e-20, "{tau}");
        }
    }

    #[test]
    fn worked_example() {
        let c = composite_reference(&[2f64.ln()], &[[1.0, 0.5, 0.25]], &[1.0], &[3.0], [0.0; 3]);
        assert!((c.opacity - 0.5).abs() < 1e-15);
        assert!((c.rgb[0] - 0.5).abs() < 1e-15 && (c.rgb[2] - 0.125).abs() < 1e-15);
        assert!((c.depth - 1.5).abs() < 1e-15);
    }

    #[test]
    fn homogeneous_slab_closed_form() {
        // sigma = 0.7 over length L = 2 split into many steps: T = exp(-sigma L) regardless of n.
        for n in [1usize, 7, 1000] {
            let d = 2.0 / n as f64;
            let s = vec![0.7; n];
            let c = vec![[1.0; 3]; n];
            let dl = vec![d; n];
            let t: Vec<f64> = (0..n).map(|i| (i as f64 + 0.5) * d).collect();
            let r = composite_reference(&s, &c, &dl, &t, [0.0; 3]);
            assert!((r.transmittance - (-1.4f64).exp()).abs() < 1e-12, "n={n}");
            assert!((r.rgb[0] - (1.0 - (-1.4f64).exp())).abs() < 1e-12);
        }
    }

    #[test]
    fn tiny_tau_keeps_precision_in_f32() {
        let a = alpha_from_tau(1e-9f32);
        assert!((a - 1e-9).abs() < 1e-15, "{a}");
    }
}
