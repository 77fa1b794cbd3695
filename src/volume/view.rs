//! A borrowed view of a feature grid in either layout, which is all that sampling, the gradient
//! scatter and rendering need: the values, the grid geometry, and where each vertex's features live.
//!
//! A vertex's features are one **row** of `data` (`data[row F .. row F + F]`):
//! - dense layout: `row = (z R + y) R + x` ([`super::vertex_index`] / F);
//! - brick layout ([`super::SparseVolume`]): `row = slot B^3 + (lz B + ly) B + lx`, with
//!   `slot = index[brick]`; slot 0 is the empty brick every absent brick maps to.

use super::sparse::{in_empty_slot, BRICK, BRICK3};
use crate::dataset::Aabb;
use crate::math::trilinear::{corner_offset, trilinear_cell, trilinear_weights};
use crate::math::Real;
use glam::Vec3;

#[derive(Clone, Copy, Debug)]
pub struct GridView<'a, T> {
    /// `rows * channels` values.
    pub data: &'a [T],
    /// Vertices per axis.
    pub res: usize,
    pub channels: usize,
    /// The world-space box the grid spans.
    pub scene_box: Aabb,
    pub space: super::VolumeSpace,
    /// `None`: dense layout. `Some(index)`: brick layout, slot of brick `(bz nb + by) nb + bx`.
    pub bricks: Option<&'a [u32]>,
    /// View frames per row ([`crate::math::frame`]; `None`: the identity everywhere).
    pub frames: Option<&'a [[f32; 4]]>,
}

/// The 8 corner rows and trilinear weights of one sample, corner order of [`trilinear_weights`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Corners<T> {
    pub rows: [u32; 8],
    pub w: [T; 8],
}

impl<'a, T: Real> GridView<'a, T> {
    /// A dense grid (layout of [`super::vertex_index`]).
    pub fn dense(data: &'a [T], res: usize, channels: usize, scene_box: Aabb) -> Self {
        debug_assert_eq!(data.len(), res * res * res * channels);
        Self { data, res, channels, scene_box, space: super::VolumeSpace::Box, bricks: None, frames: None }
    }

    /// The same grid geometry and layout over another array of the same shape (e.g. Adam moments).
    pub fn with_data<'b>(&self, data: &'b [T]) -> GridView<'b, T>
    where
        'a: 'b,
    {
        debug_assert_eq!(data.len(), self.data.len());
        GridView { data, res: self.res, channels: self.channels, scene_box: self.scene_box, space: self.space, bricks: self.bricks, frames: self.frames }
    }

    /// The same view in `space`.
    pub fn in_space(self, space: super::VolumeSpace) -> Self {
        Self { space, ..self }
    }

    /// World point -> continuous grid units in `[0, R-1]^3` (unclamped).
    #[inline]
    pub fn grid_from_world(&self, p_in_world: Vec3) -> Vec3 {
        (p_in_world - self.scene_box.min) / self.scene_box.size() * (self.res - 1) as f32
    }

    /// Grid-box point of vertex `[x, y, z]` (the inverse of [`GridView::grid_from_world`] at a vertex).
    #[inline]
    pub fn vertex_point(&self, v: [usize; 3]) -> Vec3 {
        self.scene_box.min + Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32) / (self.res - 1) as f32 * self.scene_box.size()
    }

    /// World-space edge length of one voxel (the smallest over the axes).
    pub fn voxel_size(&self) -> f32 {
        self.scene_box.size().min_element() / (self.res - 1) as f32
    }

    /// Row of vertex `(x, y, z)`.
    #[inline(always)]
    pub fn row(&self, x: usize, y: usize, z: usize) -> u32 {
        match self.bricks {
            None => ((z * self.res + y) * self.res + x) as u32,
            Some(index) => {
                let nb = self.res.div_ceil(BRICK);
                let slot = index[((z / BRICK) * nb + y / BRICK) * nb + x / BRICK] as usize;
                (slot * BRICK3 + ((z % BRICK) * BRICK + y % BRICK) * BRICK + x % BRICK) as u32
            }
        }
    }

    /// Rows of the 8 corners of the cell with base vertex `b` (each `b[i] <= R - 2`).
    #[inline(always)]
    pub fn corner_rows(&self, b: [usize; 3]) -> [u32; 8] {
        match self.bricks {
            None => {
                let base = ((b[2] * self.res + b[1]) * self.res + b[0]) as u32;
                let (sy, sz) = (self.res as u32, (self.res * self.res) as u32);
                [base, base + 1, base + sy, base + sy + 1, base + sz, base + sz + 1, base + sz + sy, base + sz + sy + 1]
            }
            Some(index) => {
                let nb = self.res.div_ceil(BRICK);
                let l = [b[0] % BRICK, b[1] % BRICK, b[2] % BRICK];
                if l[0] < BRICK - 1 && l[1] < BRICK - 1 && l[2] < BRICK - 1 {
                    // the cell lies inside one brick (27 of 64 cells): one index lookup
                    let slot = index[((b[2] / BRICK) * nb + b[1] / BRICK) * nb + b[0] / BRICK] as usize;
                    let base = (slot * BRICK3 + (l[2] * BRICK + l[1]) * BRICK + l[0]) as u32;
                    let (sy, sz) = (BRICK as u32, (BRICK * BRICK) as u32);
                    return [base, base + 1, base + sy, base + sy + 1, base + sz, base + sz + 1, base + sz + sy, base + sz + sy + 1];
                }
                std::array::from_fn(|k| {
                    let o = corner_offset(k);
                    self.row(b[0] + o[0], b[1] + o[1], b[2] + o[2])
                })
            }
        }
    }

    /// Whether every corner of `c` is in the empty brick (slot 0 of a brick layout), so the gather
    /// is the empty feature whatever the weights. Never true for a dense grid.
    #[inline(always)]
    pub fn all_empty(&self, c: &Corners<T>) -> bool {
        self.bricks.is_some() && c.rows.iter().all(|&r| in_empty_slot(r))
    }

    /// Corner rows and weights at grid-unit point `g` (clamped into the grid).
    #[inline(always)]
    pub fn corners(&self, g: [T; 3]) -> Corners<T> {
        let (b, f) = trilinear_cell(g, self.res);
        Corners { rows: self.corner_rows(b), w: trilinear_weights(f) }
    }

    /// `out[c] = sum_k w_k V[row_k, c]`, the channel count fixed at compile time (the hot path).
    #[inline(always)]
    pub fn gather_corners<const F: usize>(&self, c: &Corners<T>) -> [T; F] {
        debug_assert_eq!(self.channels, F);
        let mut out = [T::zero(); F];
        for k in 0..8 {
            let o = c.rows[k] as usize * F;
            let src: &[T; F] = self.data[o..o + F].try_into().expect("F values");
            for ch in 0..F {
                out[ch] = c.w[k].mul_add(src[ch], out[ch]);
            }
        }
        out
    }

    /// The view frame at a lookup: the blend of its corners' frames ([`crate::math::frame::blend_frames`],
    /// not normalised); `None` where the view has no frames or the blend is the identity.
    #[inline]
    pub fn frame_at(&self, c: &Corners<T>) -> Option<[f32; 4]> {
        let frames = self.frames?;
        let q: [[f32; 4]; 8] = std::array::from_fn(|k| frames[c.rows[k] as usize]);
        if q.iter().all(|&f| crate::math::frame::is_identity_frame(f)) {
            return None;
        }
        let w: [f32; 8] = std::array::from_fn(|k| c.w[k].to_f32().unwrap_or(0.0));
        Some(crate::math::frame::blend_frames(&q, &w))
    }

    /// Trilinear features at grid-unit point `g` (clamped into the grid).
    #[inline(always)]
    pub fn gather_fixed<const F: usize>(&self, g: [T; 3]) -> [T; F] {
        self.gather_corners::<F>(&self.corners(g))
    }

    /// The dense grid (f32) this view stands for.
    pub fn to_dense(&self) -> super::DenseVolume {
        use rayon::prelude::*;
        let (r, f) = (self.res, self.channels);
        let mut data = vec![0.0f32; r * r * r * f];
        data.par_chunks_mut(r * r * f).enumerate().for_each(|(z, slab)| {
            for y in 0..r {
                for x in 0..r {
                    let (o, i) = (self.row(x, y, z) as usize * f, (y * r + x) * f);
                    for c in 0..f {
                        slab[i + c] = self.data[o + c].to_f32().unwrap_or(f32::NAN);
                    }
                }
            }
        });
        let frames = self.frames.map(|fr| {
            let mut out = Vec::with_capacity(r * r * r);
            for z in 0..r {
                for y in 0..r {
                    out.extend((0..r).map(|x| fr[self.row(x, y, z) as usize]));
                }
            }
            out
        });
        super::DenseVolume { res: r, channels: f, scene_box: self.scene_box, space: self.space, data, frames }
    }

    /// [`GridView::gather_fixed`] for any channel count.
    pub fn gather(&self, g: [T; 3], out: &mut [T]) {
        let c = self.corners(g);
        let f = self.channels;
        out[..f].fill(T::zero());
        for k in 0..8 {
            let o = c.rows[k] as usize * f;
            for ch in 0..f {
                out[ch] = out[ch] + c.w[k] * self.data[o + ch];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::{gather, DenseVolume, SparseVolume};

    #[test]
    fn dense_view_matches_the_dense_gather_and_its_rows() {
        let v = DenseVolume::random(6, 3, Aabb::cube(1.0), 1.0, 2);
        let view = v.view();
        let (mut a, mut b) = ([0.0; 3], [0.0; 3]);
        for g in [[0.0, 0.0, 0.0], [1.3, 4.2, 2.9], [5.0, 5.0, 5.0], [4.999, 0.2, 3.5]] {
            gather(&v.data, 6, 3, g, &mut a);
            view.gather(g, &mut b);
            assert_eq!(a, b);
            assert!(view.gather_fixed::<3>(g).iter().zip(&a).all(|(x, y)| (x - y).abs() < 1e-6), "fused and plain sums agree");
        }
        assert_eq!(view.corner_rows([1, 2, 3]), std::array::from_fn(|k| {
            let o = corner_offset(k);
            view.row(1 + o[0], 2 + o[1], 3 + o[2])
        }));
    }

    #[test]
    fn brick_view_matches_the_dense_grid_everywhere_when_every_brick_is_kept() {
        let res = 11; // padded last bricks
        let v = DenseVolume::random(res, 2, Aabb::cube(1.0), 1.0, 3);
        let s = SparseVolume::full(&v, &[0.0, 0.0]);
        let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
        for g in [[0.0, 0.0, 0.0], [3.5, 3.99, 4.01], [10.0, 10.0, 10.0], [7.9, 0.3, 9.2], [8.0, 4.0, 3.0]] {
            gather(&v.data, res, 2, g, &mut a);
            s.view().gather(g, &mut b);
            assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-6), "{g:?}: {a:?} vs {b:?}");
        }
    }
}
