//! Sparse feature volumes: the grid cut into bricks of `BRICK^3` vertices, of which only the
//! occupied ones are stored; every vertex of an absent brick holds the renderer's empty feature.
//!
//! Brick `(bx, by, bz)` holds vertices `[bx B, bx B + B) x ...`; slot layout inside a brick is
//! `((lz B + ly) B + lx) F + c`. A brick is kept when one of its vertices has density above a
//! threshold, dilated by one brick in every direction, so interpolation next to anything visible
//! reads the same vertices as the dense grid.

use super::{vertex_index, DenseVolume};
use crate::dataset::Aabb;
use crate::math::trilinear::{corner_offset, trilinear_cell, trilinear_weights};

/// Vertices per brick edge: 4 keeps 18-23 % of the bricks of the trained table and toy at 128^3
/// where 8 keeps 36-38 % (same test PSNR), for an index of `(R/4)^3` entries.
pub const BRICK: usize = 4;
/// Index entry of an absent brick.
pub const ABSENT: u32 = u32::MAX;

#[derive(Clone, Debug, PartialEq)]
pub struct SparseVolume {
    pub res: usize,
    pub channels: usize,
    pub scene_box: Aabb,
    /// Bricks per axis, `ceil(res / BRICK)`.
    pub bricks_per_axis: usize,
    /// Slot of brick `(bz nb + by) nb + bx`, or [`ABSENT`].
    pub index: Vec<u32>,
    /// `slots * BRICK^3 * channels` values.
    pub data: Vec<f32>,
    /// The feature of every vertex in an absent brick.
    pub empty: Vec<f32>,
}

const BRICK3: usize = BRICK * BRICK * BRICK;

impl SparseVolume {
    /// Keep the bricks marked in `keep` (one flag per brick, index order of [`SparseVolume::index`]).
    pub fn from_dense(v: &DenseVolume, keep: &[bool], empty: &[f32]) -> Self {
        let nb = v.res.div_ceil(BRICK);
        assert_eq!(keep.len(), nb * nb * nb);
        assert_eq!(empty.len(), v.channels);
        let f = v.channels;
        let mut index = vec![ABSENT; keep.len()];
        let mut data = Vec::new();
        for (b, _) in keep.iter().enumerate().filter(|(_, &k)| k) {
            index[b] = (data.len() / (BRICK3 * f)) as u32;
            let (bx, by, bz) = (b % nb, (b / nb) % nb, b / (nb * nb));
            for lz in 0..BRICK {
                for ly in 0..BRICK {
                    for lx in 0..BRICK {
                        let (x, y, z) = (bx * BRICK + lx, by * BRICK + ly, bz * BRICK + lz);
                        if x < v.res && y < v.res && z < v.res {
                            let i = vertex_index(v.res, f, x, y, z, 0);
                            data.extend_from_slice(&v.data[i..i + f]);
                        } else {
                            data.extend_from_slice(empty); // padding past the grid's last vertex
                        }
                    }
                }
            }
        }
        Self { res: v.res, channels: f, scene_box: v.scene_box, bricks_per_axis: nb, index, data, empty: empty.to_vec() }
    }

    /// Stored bricks.
    pub fn brick_count(&self) -> usize {
        self.data.len() / (BRICK3 * self.channels)
    }

    /// Fraction of the bricks that are stored.
    pub fn kept_fraction(&self) -> f64 {
        self.brick_count() as f64 / self.index.len().max(1) as f64
    }

    /// Bytes of feature storage (bricks and index).
    pub fn bytes(&self) -> usize {
        self.data.len() * 4 + self.index.len() * 4
    }

    /// The features of vertex `(x, y, z)`.
    #[inline]
    pub fn vertex(&self, x: usize, y: usize, z: usize) -> &[f32] {
        let nb = self.bricks_per_axis;
        let slot = self.index[((z / BRICK) * nb + y / BRICK) * nb + x / BRICK];
        if slot == ABSENT {
            return &self.empty;
        }
        let local = ((z % BRICK) * BRICK + y % BRICK) * BRICK + x % BRICK;
        let o = (slot as usize * BRICK3 + local) * self.channels;
        &self.data[o..o + self.channels]
    }

    /// Trilinear features at grid-unit point `g` (clamped into the grid), as the dense `gather`.
    pub fn gather(&self, g: [f32; 3], out: &mut [f32]) {
        let (b, f) = trilinear_cell(g, self.res);
        let w = trilinear_weights(f);
        out[..self.channels].fill(0.0);
        for (k, wk) in w.iter().enumerate() {
            let o = corner_offset(k);
            let src = self.vertex(b[0] + o[0], b[1] + o[1], b[2] + o[2]);
            for c in 0..self.channels {
                out[c] += wk * src[c];
            }
        }
    }

    /// The dense grid this volume stands for.
    pub fn to_dense(&self) -> DenseVolume {
        let (r, f) = (self.res, self.channels);
        let mut v = DenseVolume::filled(r, f, self.scene_box, 0.0);
        for z in 0..r {
            for y in 0..r {
                for x in 0..r {
                    let i = vertex_index(r, f, x, y, z, 0);
                    v.data[i..i + f].copy_from_slice(self.vertex(x, y, z));
                }
            }
        }
        v
    }
}

/// Bricks holding a vertex with `density > threshold` (`density` per vertex, dense vertex order),
/// dilated by `dilate` bricks.
pub fn occupied_bricks(res: usize, density: &[f32], threshold: f32, dilate: usize) -> Vec<bool> {
    let nb = res.div_ceil(BRICK);
    let mut hit = vec![false; nb * nb * nb];
    for z in 0..res {
        for y in 0..res {
            for x in 0..res {
                if density[(z * res + y) * res + x] > threshold {
                    hit[((z / BRICK) * nb + y / BRICK) * nb + x / BRICK] = true;
                }
            }
        }
    }
    let mut keep = vec![false; hit.len()];
    let d = dilate as isize;
    for bz in 0..nb as isize {
        for by in 0..nb as isize {
            for bx in 0..nb as isize {
                if !hit[((bz as usize) * nb + by as usize) * nb + bx as usize] {
                    continue;
                }
                for dz in -d..=d {
                    for dy in -d..=d {
                        for dx in -d..=d {
                            let (x, y, z) = (bx + dx, by + dy, bz + dz);
                            if (0..nb as isize).contains(&x) && (0..nb as isize).contains(&y) && (0..nb as isize).contains(&z) {
                                keep[((z as usize) * nb + y as usize) * nb + x as usize] = true;
                            }
                        }
                    }
                }
            }
        }
    }
    keep
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::gather;

    #[test]
    fn kept_bricks_read_like_the_dense_grid_and_absent_ones_read_empty() {
        let res = 21; // not a multiple of the brick size: the last bricks are padded
        let v = DenseVolume::random(res, 3, Aabb::cube(1.0), 1.0, 4);
        let nb = res.div_ceil(BRICK);
        let mut density = vec![0.0; res * res * res];
        density[(res + 1) * res + 1] = 1.0; // one dense vertex, (1, 1, 1), in brick (0, 0, 0)
        let keep = occupied_bricks(res, &density, 0.5, 1);
        assert_eq!(keep.iter().filter(|&&k| k).count(), 8, "brick (0,0,0) dilated by one: 2x2x2 bricks");
        let empty = [9.0, 8.0, 7.0];
        let s = SparseVolume::from_dense(&v, &keep, &empty);
        assert_eq!(s.brick_count(), 8);
        assert!((s.kept_fraction() - 8.0 / (nb * nb * nb) as f64).abs() < 1e-12);
        let (mut a, mut b) = ([0.0; 3], [0.0; 3]);
        // bricks (0..2)^3 are kept: vertices 0..2B-1 on every axis
        let m = (2 * BRICK - 1) as f32 - 0.01;
        for g in [[1.3, 2.2, 0.9 * m], [m, m, m], [0.5 * m, 0.1, 0.3], [0.0, 0.0, 0.0]] {
            gather(&v.data, res, 3, g, &mut a);
            s.gather(g, &mut b);
            assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-6), "{g:?}: {a:?} vs {b:?}");
        }
        s.gather([20.0, 20.0, 20.0], &mut b);
        assert_eq!(b, empty);
        let d = s.to_dense();
        assert_eq!(&d.data[..3], &v.data[..3]);
        assert_eq!(&d.data[d.data.len() - 3..], &empty);
    }
}
