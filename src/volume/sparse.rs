//! Sparse feature volumes: the grid cut into bricks of `BRICK^3` vertices, of which only the
//! occupied ones are stored; every vertex of an absent brick holds the renderer's empty feature.
//!
//! Brick `(bx, by, bz)` holds vertices `[bx B, bx B + B) x ...`; slot layout inside a brick is
//! `((lz B + ly) B + lx) F + c`. Slot 0 is the **empty brick**: every vertex holds the empty
//! feature, and every absent brick's index entry is 0, so a read never branches on absence
//! ([`super::GridView`]). Stored bricks are slots `1..`. A brick is kept when it is near anything
//! visible (a vertex denser than a threshold, or an occupied occupancy cell), dilated by one brick in
//! every direction, so interpolation next to anything visible reads the same vertices as the dense
//! grid.

use super::{vertex_index, DenseVolume, GridView};
use crate::dataset::Aabb;
use rayon::prelude::*;

/// Vertices per brick edge: 4 keeps 18-23 % of the bricks of the trained table and toy at 128^3
/// where 8 keeps 36-38 % (same test PSNR), for an index of `(R/4)^3` entries.
pub const BRICK: usize = 4;
/// Vertices per brick.
pub const BRICK3: usize = BRICK * BRICK * BRICK;
/// The slot every absent brick maps to (it holds the empty feature).
pub const EMPTY_SLOT: u32 = 0;

/// Whether a row of a brick layout lies in the empty slot (it reads the empty feature and takes no
/// gradient).
#[inline(always)]
pub fn in_empty_slot(row: u32) -> bool {
    row as usize / BRICK3 == EMPTY_SLOT as usize
}

#[derive(Clone, Debug, PartialEq)]
pub struct SparseVolume {
    pub res: usize,
    pub channels: usize,
    pub scene_box: Aabb,
    pub space: super::VolumeSpace,
    /// Bricks per axis, `ceil(res / BRICK)`.
    pub bricks_per_axis: usize,
    /// Slot of brick `(bz nb + by) nb + bx`; [`EMPTY_SLOT`] for an absent brick.
    pub index: Vec<u32>,
    /// Brick number of each slot (`u32::MAX` for the empty slot 0).
    pub brick_of_slot: Vec<u32>,
    /// `slots * BRICK^3 * channels` values, slot 0 first (the empty feature at every vertex).
    pub data: Vec<f32>,
    /// View frames per row ([`crate::math::frame`]; the empty slot's the identity), `None` for
    /// trained volumes.
    pub frames: Option<Vec<[f32; 4]>>,
}

impl SparseVolume {
    /// Keep the bricks marked in `keep` (one flag per brick, index order of [`SparseVolume::index`]).
    pub fn from_dense(v: &DenseVolume, keep: &[bool], empty: &[f32]) -> Self {
        let nb = v.res.div_ceil(BRICK);
        assert_eq!(keep.len(), nb * nb * nb);
        let mut s = Self::layout(v.res, v.channels, v.scene_box, v.space, keep, empty);
        let f = v.channels;
        let dense = v.view();
        s.fill_bricks(|x, y, z, out| {
            if x < v.res && y < v.res && z < v.res {
                let r = dense.row(x, y, z) as usize * f;
                out.copy_from_slice(&v.data[r..r + f]);
            } else {
                out.copy_from_slice(empty); // padding past the grid's last vertex
            }
        });
        if let Some(fr) = &v.frames {
            s.frames = Some((0..s.rows()).map(|row| s.vertex_of_row(row).filter(|c| c.iter().all(|&i| i < v.res)).map_or(crate::math::frame::IDENTITY_FRAME, |[x, y, z]| fr[dense.row(x, y, z) as usize])).collect());
        }
        s
    }

    /// Every brick kept: the brick layout of a dense grid (`empty` fills only slot 0 and padding).
    pub fn full(v: &DenseVolume, empty: &[f32]) -> Self {
        let nb = v.res.div_ceil(BRICK);
        Self::from_dense(v, &vec![true; nb * nb * nb], empty)
    }

    /// No brick stored: every vertex reads `empty`.
    pub fn empty(res: usize, channels: usize, scene_box: Aabb, space: super::VolumeSpace, empty: &[f32]) -> Self {
        let nb = res.div_ceil(BRICK);
        Self::layout(res, channels, scene_box, space, &vec![false; nb * nb * nb], empty)
    }

    /// Index and slots for the kept bricks (in brick order), the empty brick filled, the kept ones zero.
    fn layout(res: usize, channels: usize, scene_box: Aabb, space: super::VolumeSpace, keep: &[bool], empty: &[f32]) -> Self {
        assert!(res >= 2, "a grid needs at least 2 vertices per axis");
        assert_eq!(empty.len(), channels);
        let nb = res.div_ceil(BRICK);
        let mut index = vec![EMPTY_SLOT; nb * nb * nb];
        let mut brick_of_slot = vec![u32::MAX];
        for (b, _) in keep.iter().enumerate().filter(|(_, &k)| k) {
            index[b] = brick_of_slot.len() as u32;
            brick_of_slot.push(b as u32);
        }
        let mut data = vec![0.0; brick_of_slot.len() * BRICK3 * channels];
        for row in data[..BRICK3 * channels].chunks_exact_mut(channels) {
            row.copy_from_slice(empty);
        }
        Self { res, channels, scene_box, space, bricks_per_axis: nb, index, brick_of_slot, data, frames: None }
    }

    /// Fill every stored vertex (slots 1..) from `f(x, y, z, out)`, in parallel over slots.
    /// Vertices past the grid's last one (padding) get called too, with coordinates `>= res`.
    pub fn fill_bricks(&mut self, f: impl Fn(usize, usize, usize, &mut [f32]) + Sync) {
        let (nb, ch) = (self.bricks_per_axis, self.channels);
        let bos = &self.brick_of_slot;
        self.data.par_chunks_mut(BRICK3 * ch).enumerate().skip(1).for_each(|(slot, brick)| {
            let b = bos[slot] as usize;
            let (bx, by, bz) = (b % nb, (b / nb) % nb, b / (nb * nb));
            for (local, out) in brick.chunks_exact_mut(ch).enumerate() {
                let (lx, ly, lz) = (local % BRICK, (local / BRICK) % BRICK, local / (BRICK * BRICK));
                f(bx * BRICK + lx, by * BRICK + ly, bz * BRICK + lz, out);
            }
        });
    }

    /// The read-only view sampling and rendering use.
    pub fn view(&self) -> GridView<'_, f32> {
        GridView { data: &self.data, res: self.res, channels: self.channels, scene_box: self.scene_box, space: self.space, bricks: Some(&self.index), frames: self.frames.as_deref() }
    }

    /// Slots, the empty one included.
    pub fn slots(&self) -> usize {
        self.brick_of_slot.len()
    }

    /// Stored bricks (the empty slot not counted).
    pub fn brick_count(&self) -> usize {
        self.slots() - 1
    }

    /// Rows of `data` (vertices stored, the empty brick's included).
    pub fn rows(&self) -> usize {
        self.slots() * BRICK3
    }

    /// Fraction of the bricks that are stored.
    pub fn kept_fraction(&self) -> f64 {
        self.brick_count() as f64 / self.index.len().max(1) as f64
    }

    /// Which bricks are stored, one flag per brick.
    pub fn kept(&self) -> Vec<bool> {
        self.index.iter().map(|&s| s != EMPTY_SLOT).collect()
    }

    /// Bytes of feature storage (bricks and index).
    pub fn bytes(&self) -> usize {
        self.data.len() * 4 + self.index.len() * 4 + self.brick_of_slot.len() * 4
    }

    /// The feature every vertex of an absent brick holds.
    pub fn empty_feature(&self) -> &[f32] {
        &self.data[..self.channels]
    }

    /// Replace the empty feature (the renderer it belongs to changed).
    pub fn set_empty_feature(&mut self, empty: &[f32]) {
        for row in self.data[..BRICK3 * self.channels].chunks_exact_mut(self.channels) {
            row.copy_from_slice(empty);
        }
    }

    /// World-space edge length of one voxel (the smallest over the axes).
    pub fn voxel_size(&self) -> f32 {
        self.view().voxel_size()
    }

    /// Vertex coordinates of a stored row (slots 1..), `None` for the empty slot.
    #[inline]
    pub fn vertex_of_row(&self, row: usize) -> Option<[usize; 3]> {
        let (slot, local) = (row / BRICK3, row % BRICK3);
        let b = *self.brick_of_slot.get(slot).filter(|&&b| b != u32::MAX)? as usize;
        let nb = self.bricks_per_axis;
        Some([(b % nb) * BRICK + local % BRICK, ((b / nb) % nb) * BRICK + (local / BRICK) % BRICK, (b / (nb * nb)) * BRICK + local / (BRICK * BRICK)])
    }

    /// The features of vertex `(x, y, z)`.
    #[inline]
    pub fn vertex(&self, x: usize, y: usize, z: usize) -> &[f32] {
        let o = self.view().row(x, y, z) as usize * self.channels;
        &self.data[o..o + self.channels]
    }

    /// Trilinear features at grid-unit point `g` (clamped into the grid), as the dense `gather`.
    pub fn gather(&self, g: [f32; 3], out: &mut [f32]) {
        self.view().gather(g, out)
    }

    /// The dense grid this volume stands for.
    pub fn to_dense(&self) -> DenseVolume {
        self.view().to_dense()
    }

    /// An array in this volume's row layout (`rows * channels` values, e.g. Adam moments) as a dense
    /// grid; absent vertices read slot 0's values.
    pub fn rows_to_dense(&self, values: &[f32]) -> Vec<f32> {
        Self { data: values.to_vec(), ..self.clone_layout() }.to_dense().data
    }

    /// A dense array (`res^3 * channels`) in this volume's row layout (the empty slot's rows zero).
    pub fn dense_to_rows(&self, dense: &[f32]) -> Vec<f32> {
        let (r, f) = (self.res, self.channels);
        let mut s = self.clone_layout();
        s.data = vec![0.0; self.data.len()];
        s.fill_bricks(|x, y, z, out| {
            if x < r && y < r && z < r {
                let i = vertex_index(r, f, x, y, z, 0);
                out.copy_from_slice(&dense[i..i + f]);
            } else {
                out.fill(0.0);
            }
        });
        s.data
    }

    /// The same bricks with no data (for re-filling).
    fn clone_layout(&self) -> Self {
        Self { data: Vec::new(), index: self.index.clone(), brick_of_slot: self.brick_of_slot.clone(), frames: None, ..*self }
    }

    /// Trilinear resampling (align-corners, as `grid::resample`) of `src` (any layout, same box) onto
    /// the bricks `keep` of a grid of `new_res` vertices; absent bricks read `empty`.
    pub fn resampled_from(src: &GridView<'_, f32>, new_res: usize, keep: &[bool], empty: &[f32]) -> Self {
        let mut s = Self::layout(new_res, src.channels, src.scene_box, src.space, keep, empty);
        s.fill_resampled(src);
        s
    }

    /// Fill every stored vertex by trilinear resampling of `src` (align-corners: vertex `x'` reads
    /// `src` at `x' (R_src - 1) / (R - 1)`; padding vertices read the clamped edge).
    fn fill_resampled(&mut self, src: &GridView<'_, f32>) {
        let scale = (src.res - 1) as f32 / (self.res - 1) as f32;
        self.fill_bricks(|x, y, z, o| src.gather([x as f32 * scale, y as f32 * scale, z as f32 * scale], o));
    }

    /// A volume of `res` vertices per axis over `scene_box` holding the bricks in `keep` (the others
    /// read `empty`), each stored vertex sampled from `field` at its grid point: `field` is read at
    /// grid units of a march at `field_res` vertices per axis (vertex `x` reads
    /// `x (field_res - 1) / (res - 1)`).
    #[allow(clippy::too_many_arguments)]
    pub fn sampled_from<const F: usize, E: super::FeatureField<f32>>(res: usize, scene_box: Aabb, space: super::VolumeSpace, keep: &[bool], empty: &[f32], field: &E, field_res: usize) -> Self {
        let mut s = Self::layout(res, F, scene_box, space, keep, empty);
        let scale = (field_res - 1) as f32 / (res - 1) as f32;
        s.fill_bricks(|x, y, z, o| {
            let l = field.lookup([x as f32 * scale, y as f32 * scale, z as f32 * scale]);
            o.copy_from_slice(&field.gather::<F>(&l));
        });
        s
    }

    /// A copy holding only the bricks in `keep` that are stored here (the others read the empty
    /// feature).
    pub fn subset(&self, keep: &[bool]) -> Self {
        let keep: Vec<bool> = keep.iter().zip(&self.index).map(|(&k, &s)| k && s != EMPTY_SLOT).collect();
        let mut s = Self::layout(self.res, self.channels, self.scene_box, self.space, &keep, self.empty_feature());
        let f = self.channels;
        let bricks = BRICK3 * f;
        for slot in 1..s.slots() {
            let old = self.index[s.brick_of_slot[slot] as usize] as usize;
            s.data[slot * bricks..(slot + 1) * bricks].copy_from_slice(&self.data[old * bricks..(old + 1) * bricks]);
        }
        if let Some(fr) = &self.frames {
            let mut out = vec![crate::math::frame::IDENTITY_FRAME; s.rows()];
            for slot in 1..s.slots() {
                let old = self.index[s.brick_of_slot[slot] as usize] as usize;
                out[slot * BRICK3..(slot + 1) * BRICK3].copy_from_slice(&fr[old * BRICK3..(old + 1) * BRICK3]);
            }
            s.frames = Some(out);
        }
        s
    }
}

/// `src` resampled at every row of `dst`'s layout (`dst.rows() * channels` values): vertex `x'` of
/// `dst` reads `src` at `x' (R_src - 1) / (R_dst - 1)`; padding vertices read the clamped edge.
pub fn resample_rows(src: &GridView<'_, f32>, dst: &SparseVolume) -> Vec<f32> {
    let mut out = SparseVolume { data: vec![0.0; dst.data.len()], ..dst.clone_layout() };
    out.fill_resampled(src);
    out.data
}

/// Dilate a brick mask by `d` bricks in every direction (`nb^3` flags).
pub fn dilate_bricks(hit: &[bool], nb: usize, d: usize) -> Vec<bool> {
    let mut keep = vec![false; hit.len()];
    let d = d as isize;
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
    use crate::volume::{gather, resample};

    #[test]
    fn kept_bricks_read_like_the_dense_grid_and_absent_ones_read_empty() {
        let res = 21; // not a multiple of the brick size: the last bricks are padded
        let v = DenseVolume::random(res, 3, Aabb::cube(1.0), 1.0, 4);
        let nb = res.div_ceil(BRICK);
        let mut hit = vec![false; nb * nb * nb];
        hit[0] = true; // one occupied brick, (0, 0, 0)
        let keep = dilate_bricks(&hit, nb, 1);
        assert_eq!(keep.iter().filter(|&&k| k).count(), 8, "brick (0,0,0) dilated by one: 2x2x2 bricks");
        let empty = [9.0, 8.0, 7.0];
        let s = SparseVolume::from_dense(&v, &keep, &empty);
        assert_eq!(s.brick_count(), 8);
        assert_eq!(s.empty_feature(), empty);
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
        // rows <-> vertices
        for row in [BRICK3, BRICK3 + 5, 3 * BRICK3 + 63] {
            let [x, y, z] = s.vertex_of_row(row).unwrap();
            assert_eq!(s.view().row(x, y, z) as usize, row);
        }
        assert_eq!(s.vertex_of_row(3), None, "the empty slot has no vertex");
    }

    #[test]
    fn layout_round_trips_and_resampling_matches_the_dense_resample() {
        let res = 9;
        let v = DenseVolume::random(res, 2, Aabb::cube(1.0), 1.0, 5);
        let full = SparseVolume::full(&v, &[0.0, 0.0]);
        assert_eq!(full.to_dense(), v);
        assert_eq!(full.rows_to_dense(&full.dense_to_rows(&v.data)), v.data);
        let up = SparseVolume::resampled_from(&full.view(), 17, &[true; 125], &[0.0, 0.0]);
        let dense_up = resample(&v.data, res, 2, 17);
        assert!(up.to_dense().data.iter().zip(&dense_up).all(|(a, b)| (a - b).abs() < 1e-6));
        // a subset keeps exactly the chosen bricks
        let keep: Vec<bool> = (0..full.index.len()).map(|b| b % 2 == 0).collect();
        let sub = full.subset(&keep);
        assert_eq!(sub.kept(), keep);
        assert_eq!(sub.vertex(0, 0, 0), v.data[..2].to_vec().as_slice());
    }
}
