//! Grid operations generic over the scalar: gather (trilinear read), its exact transpose
//! (scatter-add of gradients), and trilinear resampling between resolutions.

use crate::math::trilinear::{corner_offset, trilinear_cell, trilinear_weights};
use crate::math::Real;

/// Flat index of channel `c` at vertex `(x, y, z)`: `((z R + y) R + x) F + c`.
#[inline(always)]
pub fn vertex_index(res: usize, channels: usize, x: usize, y: usize, z: usize, c: usize) -> usize {
    ((z * res + y) * res + x) * channels + c
}

/// Flat offsets (in values) of the 8 corners from the base vertex, corner order of
/// [`trilinear_weights`].
#[inline(always)]
pub fn corner_strides(res: usize, channels: usize) -> [usize; 8] {
    let mut s = [0; 8];
    for (k, sk) in s.iter_mut().enumerate() {
        let o = corner_offset(k);
        *sk = vertex_index(res, channels, o[0], o[1], o[2], 0);
    }
    s
}

/// `out[c] = sum_k w_k V[corner_k, c]` at grid-unit point `g` (clamped into the grid).
#[inline]
pub fn gather<T: Real>(data: &[T], res: usize, channels: usize, g: [T; 3], out: &mut [T]) {
    let (b, f) = trilinear_cell(g, res);
    let w = trilinear_weights(f);
    let base = vertex_index(res, channels, b[0], b[1], b[2], 0);
    let strides = corner_strides(res, channels);
    out[..channels].fill(T::zero());
    for k in 0..8 {
        let src = &data[base + strides[k]..base + strides[k] + channels];
        for c in 0..channels {
            out[c] = out[c] + w[k] * src[c];
        }
    }
}

/// The exact transpose of [`gather`]: `grad[corner_k, c] += w_k * d_out[c]`.
#[inline]
pub fn scatter_add<T: Real>(grad: &mut [T], res: usize, channels: usize, g: [T; 3], d_out: &[T]) {
    let (b, f) = trilinear_cell(g, res);
    let w = trilinear_weights(f);
    let base = vertex_index(res, channels, b[0], b[1], b[2], 0);
    let strides = corner_strides(res, channels);
    for k in 0..8 {
        let dst = &mut grad[base + strides[k]..base + strides[k] + channels];
        for c in 0..channels {
            dst[c] = dst[c] + w[k] * d_out[c];
        }
    }
}

/// Trilinear resampling (align-corners) from `res` to `new_res` vertices per axis: new vertex `x'`
/// reads the old grid at `x' (res-1) / (new_res-1)`.
pub fn resample<T: Real>(data: &[T], res: usize, channels: usize, new_res: usize) -> Vec<T> {
    use rayon::prelude::*;
    let scale = T::c((res - 1) as f64 / (new_res - 1) as f64);
    let mut out = vec![T::zero(); new_res * new_res * new_res * channels];
    out.par_chunks_mut(new_res * new_res * channels).enumerate().for_each(|(z, slab)| {
        for y in 0..new_res {
            for x in 0..new_res {
                let g = [T::c(x as f64) * scale, T::c(y as f64) * scale, T::c(z as f64) * scale];
                let o = (y * new_res + x) * channels;
                gather(data, res, channels, g, &mut slab[o..o + channels]);
            }
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn affine_grid(res: usize) -> Vec<f64> {
        // V(x,y,z) = [1 + 2x - y + 0.5z, 3z] is reproduced exactly by trilinear interpolation.
        let mut v = vec![0.0; res * res * res * 2];
        for z in 0..res {
            for y in 0..res {
                for x in 0..res {
                    let (xf, yf, zf) = (x as f64, y as f64, z as f64);
                    v[vertex_index(res, 2, x, y, z, 0)] = 1.0 + 2.0 * xf - yf + 0.5 * zf;
                    v[vertex_index(res, 2, x, y, z, 1)] = 3.0 * zf;
                }
            }
        }
        v
    }

    #[test]
    fn gather_reproduces_affine_fields() {
        let v = affine_grid(5);
        let mut out = [0.0; 2];
        for g in [[0.0, 0.0, 0.0], [1.25, 3.5, 0.75], [4.0, 4.0, 4.0], [3.999, 0.001, 2.5]] {
            gather(&v, 5, 2, g, &mut out);
            assert!((out[0] - (1.0 + 2.0 * g[0] - g[1] + 0.5 * g[2])).abs() < 1e-12);
            assert!((out[1] - 3.0 * g[2]).abs() < 1e-12);
        }
    }

    #[test]
    fn fixed_gather_matches_generic() {
        let v = affine_grid(5);
        let mut a = [0.0; 2];
        gather(&v, 5, 2, [1.3, 2.2, 3.9], &mut a);
        let b: [f64; 2] = crate::volume::GridView::dense(&v, 5, 2, crate::dataset::Aabb::cube(1.0)).gather_fixed([1.3, 2.2, 3.9]);
        assert!((a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12);
    }

    #[test]
    fn scatter_is_the_transpose_of_gather() {
        // <gather(V, g), u> == <V, scatter(u)> for random V, u.
        let res = 4;
        let v: Vec<f64> = (0..res * res * res * 3).map(|i| ((i * 7919) % 101) as f64 / 50.0 - 1.0).collect();
        let u = [0.3, -1.2, 0.7];
        let g = [1.3, 2.9, 0.4];
        let mut out = [0.0; 3];
        gather(&v, res, 3, g, &mut out);
        let lhs: f64 = out.iter().zip(&u).map(|(a, b)| a * b).sum();
        let mut grad = vec![0.0; v.len()];
        scatter_add(&mut grad, res, 3, g, &u);
        let rhs: f64 = grad.iter().zip(&v).map(|(a, b)| a * b).sum();
        assert!((lhs - rhs).abs() < 1e-12);
    }

    #[test]
    fn resample_is_exact_on_affine_fields() {
        let v = affine_grid(5);
        let up = resample(&v, 5, 2, 9);
        let s = 4.0 / 8.0;
        for (x, y, z) in [(0, 0, 0), (8, 8, 8), (3, 5, 7)] {
            let (xf, yf, zf) = (x as f64 * s, y as f64 * s, z as f64 * s);
            assert!((up[vertex_index(9, 2, x, y, z, 0)] - (1.0 + 2.0 * xf - yf + 0.5 * zf)).abs() < 1e-12);
        }
    }
}
