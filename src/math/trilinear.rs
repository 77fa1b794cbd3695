//! Trilinear interpolation on an align-corners vertex grid.
//!
//! A grid of resolution `R` has vertices `0..R` per axis; vertex 0 sits on the box minimum and vertex
//! `R-1` on the maximum. A point in *grid units* `g in [0, R-1]^3` has base vertex `floor(g)` (clamped
//! to `R-2` so the upper face interpolates inside the last cell) and fraction `f = g - base`.
//! Corner `k` (bits x=1, y=2, z=4) has weight `prod_a (bit_a ? f_a : 1 - f_a)`.
//! `value(g) = sum_k w_k V[base + offset_k]`; its gradient w.r.t. `V` is the weights themselves (the
//! scatter is the exact transpose), and w.r.t. `f_a` is `sum_k (dw_k/df_a) V_k`.

use super::Real;

/// Base vertex and fractional offset of a grid-unit point, clamped into the grid.
#[inline(always)]
pub fn trilinear_cell<T: Real>(g: [T; 3], res: usize) -> ([usize; 3], [T; 3]) {
    trilinear_cell_axes(g, [res; 3])
}

/// [`trilinear_cell`] on a grid of `res[a]` vertices along axis `a`.
#[inline(always)]
pub fn trilinear_cell_axes<T: Real>(g: [T; 3], res: [usize; 3]) -> ([usize; 3], [T; 3]) {
    let mut base = [0usize; 3];
    let mut frac = [T::zero(); 3];
    for a in 0..3 {
        let x = g[a].max(T::zero()).min(T::c((res[a] - 1) as f64));
        let b = x.floor().to_usize().unwrap_or(0).min(res[a].saturating_sub(2));
        base[a] = b;
        frac[a] = x - T::c(b as f64);
    }
    (base, frac)
}

/// The 8 corner weights for fraction `f` (corner bit order: x = 1, y = 2, z = 4).
#[inline(always)]
pub fn trilinear_weights<T: Real>(f: [T; 3]) -> [T; 8] {
    let mut w = [T::zero(); 8];
    for (k, wk) in w.iter_mut().enumerate() {
        let mut v = T::one();
        for a in 0..3 {
            v = v * if (k >> a) & 1 == 1 { f[a] } else { T::one() - f[a] };
        }
        *wk = v;
    }
    w
}

/// `dw_k / df_a` for all corners and axes: shape `[axis][corner]`.
#[inline]
pub fn trilinear_weight_grads<T: Real>(f: [T; 3]) -> [[T; 8]; 3] {
    let mut d = [[T::zero(); 8]; 3];
    for (a, da) in d.iter_mut().enumerate() {
        for (k, dk) in da.iter_mut().enumerate() {
            let mut v = T::one();
            for b in 0..3 {
                let bit = (k >> b) & 1 == 1;
                v = v * if b == a {
                    if bit { T::one() } else { -T::one() }
                } else if bit {
                    f[b]
                } else {
                    T::one() - f[b]
                };
            }
            *dk = v;
        }
    }
    d
}

/// Offset of corner `k` from the base vertex, in vertices.
#[inline(always)]
pub fn corner_offset(k: usize) -> [usize; 3] {
    [k & 1, (k >> 1) & 1, (k >> 2) & 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_sum_to_one_and_hit_corners() {
        let w = trilinear_weights([0.2f64, 0.7, 0.4]);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        let w = trilinear_weights([1.0f64, 0.0, 1.0]);
        assert_eq!(w[5], 1.0);
    }

    #[test]
    fn cell_clamps_upper_face() {
        let (b, f) = trilinear_cell([3.0f64, 0.0, 1.5], 4);
        assert_eq!(b, [2, 0, 1]);
        assert_eq!(f, [1.0, 0.0, 0.5]);
        let (b, _) = trilinear_cell([-3.0f64, 99.0, f64::NAN], 4);
        assert_eq!(b, [0, 2, 0]);
    }

    #[test]
    fn weight_grads_match_fd() {
        let f = [0.3f64, 0.55, 0.81];
        let d = trilinear_weight_grads(f);
        for a in 0..3 {
            let mut fp = f;
            let mut fm = f;
            fp[a] += 1e-6;
            fm[a] -= 1e-6;
            let (wp, wm) = (trilinear_weights(fp), trilinear_weights(fm));
            for k in 0..8 {
                assert!(((wp[k] - wm[k]) / 2e-6 - d[a][k]).abs() < 1e-8);
            }
        }
    }
}
