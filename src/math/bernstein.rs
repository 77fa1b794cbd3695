//! Bernstein polynomials: the blending functions of a Bézier free-form deformation.
//!
//! `B_{i,n}(t) = C(n, i) t^i (1 - t)^(n - i)` for `i = 0..=n`, and
//! `dB_{i,n}/dt = n (B_{i-1,n-1}(t) - B_{i,n-1}(t))` (with `B_{-1} = B_{n} = 0` at degree `n - 1`).
//! Evaluated by the de Casteljau recurrence `B_{i,k} = (1 - t) B_{i,k-1} + t B_{i-1,k-1}`, which
//! is stable for every `t` (also outside `[0, 1]`, where Newton iterates may wander).
//! The basis sums to one and has linear precision: `sum_i B_{i,n}(t) i / n = t`, so control points
//! at rest on a uniform grid reproduce the identity. Worked example: degree 2 at `t = 0.25` gives
//! `(0.5625, 0.375, 0.0625)` and derivatives `(-1.5, 1.0, 0.5)`.

/// Most control points per axis a lattice may have (degree `MAX_POINTS - 1`).
pub const MAX_POINTS: usize = 16;

/// Bernstein values and derivatives of degree `n = values.len() - 1` at `t`, written into
/// `values[..=n]` and `derivs[..=n]` (both of length `n + 1`, `1 <= n < MAX_POINTS`).
pub fn bernstein(t: f64, values: &mut [f64], derivs: &mut [f64]) {
    let m = values.len();
    debug_assert!((2..=MAX_POINTS).contains(&m) && derivs.len() == m);
    let n = m - 1;
    // degree n - 1 first, for the derivative
    let mut b = [0.0f64; MAX_POINTS];
    b[0] = 1.0;
    for k in 1..n {
        for i in (0..=k).rev() {
            let left = if i > 0 { b[i - 1] } else { 0.0 };
            b[i] = (1.0 - t) * b[i] + t * left;
        }
    }
    for i in 0..=n {
        let lo = if i > 0 { b[i - 1] } else { 0.0 };
        let hi = if i < n { b[i] } else { 0.0 };
        derivs[i] = n as f64 * (lo - hi);
        values[i] = (1.0 - t) * hi + t * lo;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn worked_example_and_identities() {
        let (mut v, mut d) = ([0.0; 3], [0.0; 3]);
        bernstein(0.25, &mut v, &mut d);
        for (a, b) in v.iter().zip([0.5625, 0.375, 0.0625]) {
            assert!((a - b).abs() < 1e-15, "{v:?}");
        }
        for (a, b) in d.iter().zip([-1.5, 1.0, 0.5]) {
            assert!((a - b).abs() < 1e-15, "{d:?}");
        }
        for m in 2..=MAX_POINTS {
            for &t in &[-0.3, 0.0, 0.1, 0.5, 0.77, 1.0, 1.4] {
                let (mut v, mut d) = (vec![0.0; m], vec![0.0; m]);
                bernstein(t, &mut v, &mut d);
                let n = (m - 1) as f64;
                assert!((v.iter().sum::<f64>() - 1.0).abs() < 1e-12, "partition of unity, m {m} t {t}");
                let lin: f64 = v.iter().enumerate().map(|(i, b)| b * i as f64 / n).sum();
                assert!((lin - t).abs() < 1e-12, "linear precision, m {m} t {t}");
                // derivative by central differences
                let h = 1e-6;
                let (mut vp, mut vm, mut dd) = (vec![0.0; m], vec![0.0; m], vec![0.0; m]);
                bernstein(t + h, &mut vp, &mut dd);
                bernstein(t - h, &mut vm, &mut dd);
                for i in 0..m {
                    let fd = (vp[i] - vm[i]) / (2.0 * h);
                    assert!((fd - d[i]).abs() < 1e-5 * (1.0 + d[i].abs()), "m {m} t {t} i {i}: fd {fd} vs {}", d[i]);
                }
            }
        }
    }
}
