//! The distortion loss of mip-NeRF 360 (Barron et al. 2022, eq. 15): for one ray whose samples are
//! disjoint intervals of length `ds_i` centred at `s_i` (increasing), with weights `w_i`,
//!
//! ```text
//! L = sum_i sum_j w_i w_j |s_i - s_j| + 1/3 sum_i w_i^2 ds_i
//! ```
//!
//! It is small when the weight sits in one short stretch of the ray (a surface) and large when it is
//! spread along it (haze, floaters). `s` is a normalised distance along the ray; cnerf uses the
//! contracted path length in grid units over `R - 1`, so the far region, where the steps grow
//! linearly in disparity, counts as much as the box.
//!
//! Gradient, with prefix sums `W_<i = sum_{j<i} w_j`, `S_<i = sum_{j<i} w_j s_j` and the suffix
//! sums `W_>i`, `S_>i`:
//!
//! ```text
//! dL/dw_i = 2 (s_i W_<i - S_<i + S_>i - s_i W_>i) + 2/3 w_i ds_i
//! ```
//!
//! O(n) per ray; [`distortion_reference`] is the O(n^2) double sum it is tested against.

use super::Real;

/// The double sum as written (O(n^2)): the reference for the tests.
pub fn distortion_reference<T: Real>(w: &[T], s: &[T], ds: &[T]) -> T {
    let mut l = T::zero();
    for i in 0..w.len() {
        for j in 0..w.len() {
            l = l + w[i] * w[j] * (s[i] - s[j]).abs();
        }
        l = l + T::c(1.0 / 3.0) * w[i] * w[i] * ds[i];
    }
    l
}

/// `L` in O(n) (samples ordered by `s`).
pub fn distortion<T: Real>(w: &[T], s: &[T], ds: &[T]) -> T {
    let (mut wsum, mut wssum, mut l) = (T::zero(), T::zero(), T::zero());
    for i in 0..w.len() {
        // each unordered pair once, both orders: 2 w_i (s_i W_<i - S_<i)
        l = l + T::c(2.0) * w[i] * (s[i] * wsum - wssum) + T::c(1.0 / 3.0) * w[i] * w[i] * ds[i];
        wsum = wsum + w[i];
        wssum = wssum + w[i] * s[i];
    }
    l
}

/// Writes `dL/dw_i` into `grad` (samples ordered by `s`); returns `L`.
pub fn distortion_grad<T: Real>(w: &[T], s: &[T], ds: &[T], grad: &mut [T]) -> T {
    let n = w.len();
    let (wtot, stot) = w.iter().zip(s).fold((T::zero(), T::zero()), |(a, b), (&wi, &si)| (a + wi, b + wi * si));
    let (mut wbefore, mut sbefore, mut l) = (T::zero(), T::zero(), T::zero());
    for i in 0..n {
        let wafter = wtot - wbefore - w[i];
        let safter = stot - sbefore - w[i] * s[i];
        // sum_j w_j |s_i - s_j|, as prefix and suffix sums
        let spread = s[i] * wbefore - sbefore + safter - s[i] * wafter;
        grad[i] = T::c(2.0) * spread + T::c(2.0 / 3.0) * w[i] * ds[i];
        l = l + w[i] * spread + T::c(1.0 / 3.0) * w[i] * w[i] * ds[i];
        wbefore = wbefore + w[i];
        sbefore = sbefore + w[i] * s[i];
    }
    l
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ray() -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let w = vec![0.05, 0.3, 0.01, 0.4, 0.2, 0.02];
        let s = vec![0.1, 0.25, 0.3, 0.32, 0.7, 1.4];
        let ds = vec![0.01, 0.01, 0.02, 0.01, 0.05, 0.0];
        (w, s, ds)
    }

    #[test]
    fn closed_forms() {
        // one interval: L = w^2 ds / 3
        assert!((distortion(&[0.6f64], &[0.4], &[0.3]) - 0.6 * 0.6 * 0.3 / 3.0).abs() < 1e-15);
        // two points: L = 2 w0 w1 |s1 - s0|
        assert!((distortion(&[0.5f64, 0.25], &[0.1, 0.9], &[0.0, 0.0]) - 2.0 * 0.5 * 0.25 * 0.8).abs() < 1e-15);
        // weight in one place is cheaper than the same weight spread out
        let one = distortion(&[1.0f64], &[0.5], &[0.01]);
        let spread = distortion(&[0.5f64, 0.5], &[0.2, 0.8], &[0.01, 0.01]);
        assert!(one < spread);
    }

    #[test]
    fn linear_time_sum_matches_the_double_sum() {
        let (w, s, ds) = ray();
        let r = distortion_reference(&w, &s, &ds);
        assert!((distortion(&w, &s, &ds) - r).abs() < 1e-14 * r.max(1.0));
        let mut g = vec![0.0; w.len()];
        assert!((distortion_grad(&w, &s, &ds, &mut g) - r).abs() < 1e-14 * r.max(1.0));
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let (w, s, ds) = ray();
        let mut g = vec![0.0; w.len()];
        distortion_grad(&w, &s, &ds, &mut g);
        for i in 0..w.len() {
            let h = 1e-6;
            let (mut wp, mut wm) = (w.clone(), w.clone());
            wp[i] += h;
            wm[i] -= h;
            let fd = (distortion_reference(&wp, &s, &ds) - distortion_reference(&wm, &s, &ds)) / (2.0 * h);
            assert!((fd - g[i]).abs() < 1e-8, "w[{i}]: fd {fd} analytic {}", g[i]);
        }
    }
}
