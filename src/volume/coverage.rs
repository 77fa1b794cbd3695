//! Emptying what no training camera sees ([`crate::camera::coverage`]): a vertex whose trilinear
//! support (the cube of its 26 neighbours) holds no point inside any training frustum takes no
//! gradient from any training ray, so its feature is a leftover, and it is set to the renderer's
//! empty feature (saving then leaves out the bricks with no density).

use super::{GridView, SparseVolume, BRICK, BRICK3};
use crate::camera::coverage::Coverage;
use glam::Vec3;
use rayon::prelude::*;

/// Projection margin (pixels) of the frustum test.
pub const COVERAGE_MARGIN_PX: f32 = 1.0;
/// Vertices within this many grid units (L-inf) of a camera centre count as seen: near its apex a
/// frustum is thinner than a voxel's diagonal (within about 2.4 voxels at a 40° field of view) and
/// may hold no vertex although rays cross the cells there. Grid units, not world ones: in a
/// contracted shell a voxel spans far more world than in the box.
pub const APEX_VOXELS: f32 = 2.5;
/// A contracted grid's outermost layer stands at infinity; its vertices are tested at the normalised
/// radius `(1 + k) - OUTER_EPS k` instead (about `1 / OUTER_EPS` inner half-sizes out, where a
/// projection is the direction's).
const OUTER_EPS: f32 = 1e-3;

/// World point of vertex `v` of `geom` (for a contracted grid, the uncontracted point; the outermost
/// layer pulled in to a large finite radius).
pub fn vertex_world(geom: &GridView<'_, f32>, v: [usize; 3]) -> Vec3 {
    let p = geom.vertex_point(v);
    match geom.space.contraction(geom.scene_box) {
        None => p,
        Some(c) => {
            let s = ((p - c.centre()) / c.half()).abs().max_element();
            let s_max = 1.0 + c.shell * (1.0 - OUTER_EPS);
            let p = if s > s_max { c.centre() + (p - c.centre()) * (s_max / s) } else { p };
            c.uncontract(p)
        }
    }
}

/// Per vertex of `geom`'s grid (dense vertex order `(z R + y) R + x`): whether any point of its
/// trilinear support lies in a frustum of `coverage` — the vertex or one of its 26 neighbours
/// projects into some camera's image ([`COVERAGE_MARGIN_PX`]), or lies within [`APEX_VOXELS`] of a
/// camera centre.
pub fn seen_vertices(geom: &GridView<'_, f32>, coverage: &Coverage) -> Vec<bool> {
    seen_by_at_least(geom, coverage, 1)
}

/// [`seen_vertices`] by at least `cameras` cameras (a vertex near a camera centre counts as seen by
/// all).
pub fn seen_by_at_least(geom: &GridView<'_, f32>, coverage: &Coverage, cameras: usize) -> Vec<bool> {
    let r = geom.res;
    let mut inside: Vec<bool> = vertex_counts(geom, coverage, cameras).map(|n| n >= cameras).collect();
    let contraction = geom.space.contraction(geom.scene_box);
    for &c in coverage.centres() {
        let p = contraction.map_or(c, |k| k.contract(c));
        let g = geom.grid_from_world(p);
        let lo = (g - Vec3::splat(APEX_VOXELS)).ceil().max(Vec3::ZERO);
        let hi = (g + Vec3::splat(APEX_VOXELS)).floor().min(Vec3::splat((r - 1) as f32));
        if lo.cmpgt(hi).any() {
            continue; // the camera stands outside the grid, farther than the margin
        }
        for z in lo.z as usize..=hi.z as usize {
            for y in lo.y as usize..=hi.y as usize {
                for x in lo.x as usize..=hi.x as usize {
                    inside[(z * r + y) * r + x] = true;
                }
            }
        }
    }
    dilate_vertices(&inside, r)
}

/// Per vertex of `geom`'s grid (dense vertex order): how many cameras of `coverage` hold it in
/// their frustum ([`COVERAGE_MARGIN_PX`]), counted up to `cap`.
pub fn camera_counts(geom: &GridView<'_, f32>, coverage: &Coverage, cap: usize) -> Vec<u8> {
    vertex_counts(geom, coverage, cap.min(u8::MAX as usize)).map(|n| n as u8).collect()
}

/// Per vertex, in dense order: the cameras whose frustum holds it, counted up to `cap`.
fn vertex_counts<'a>(geom: &'a GridView<'_, f32>, coverage: &'a Coverage, cap: usize) -> impl IndexedParallelIterator<Item = usize> + 'a {
    let r = geom.res;
    (0..r * r * r).into_par_iter().with_min_len(4096).map(move |i| coverage.count(vertex_world(geom, [i % r, (i / r) % r, i / (r * r)]), COVERAGE_MARGIN_PX, cap))
}

/// 3x3x3 dilation of a vertex mask (`r^3` flags), separably along x, y, z.
fn dilate_vertices(mask: &[bool], r: usize) -> Vec<bool> {
    let mut a = mask.to_vec();
    for stride in [1, r, r * r] {
        let b = a.clone();
        a.par_iter_mut().enumerate().for_each(|(i, out)| {
            let c = (i / stride) % r;
            *out = b[i] || (c > 0 && b[i - stride]) || (c + 1 < r && b[i + stride]);
        });
    }
    a
}

/// Set every vertex of a dense grid (`res^3 * channels` values) that `seen` leaves out to `empty`;
/// returns how many changed.
pub fn empty_unseen_dense(data: &mut [f32], res: usize, seen: &[bool], empty: &[f32]) -> usize {
    assert_eq!(seen.len(), res * res * res);
    assert_eq!(data.len(), seen.len() * empty.len());
    data.par_chunks_mut(empty.len()).zip(seen).filter(|(_, &s)| !s).map(|(out, _)| empty_one(out, empty)).sum()
}

fn empty_one(out: &mut [f32], empty: &[f32]) -> usize {
    let changed = out != empty;
    out.copy_from_slice(empty);
    usize::from(changed)
}

impl super::Volume {
    /// [`SparseVolume::empty_unseen`] or [`empty_unseen_dense`], as the volume is stored.
    pub fn empty_unseen(&mut self, seen: &[bool], empty: &[f32]) -> usize {
        match self {
            super::Volume::Sparse(s) => s.empty_unseen(seen, empty),
            super::Volume::Dense(d) => empty_unseen_dense(&mut d.data, d.res, seen, empty),
        }
    }
}

impl SparseVolume {
    /// Set every stored vertex that `seen` (dense vertex order, [`seen_vertices`]) leaves out to
    /// `empty` (padding vertices past the grid too); the layout is kept (so are optimiser moments
    /// in it), and saving drops the bricks left without density. Returns how many changed.
    pub fn empty_unseen(&mut self, seen: &[bool], empty: &[f32]) -> usize {
        let r = self.res;
        assert_eq!(seen.len(), r * r * r);
        assert_eq!(empty.len(), self.channels);
        let (nb, ch) = (self.bricks_per_axis, self.channels);
        let bos = &self.brick_of_slot;
        self.data
            .par_chunks_mut(BRICK3 * ch)
            .enumerate()
            .skip(1)
            .map(|(slot, brick)| {
                let b = bos[slot] as usize;
                let (bx, by, bz) = (b % nb, (b / nb) % nb, b / (nb * nb));
                let mut n = 0;
                for (local, out) in brick.chunks_exact_mut(ch).enumerate() {
                    let (x, y, z) = (bx * BRICK + local % BRICK, by * BRICK + (local / BRICK) % BRICK, bz * BRICK + local / (BRICK * BRICK));
                    if !(x < r && y < r && z < r && seen[(z * r + y) * r + x]) {
                        n += empty_one(out, empty);
                    }
                }
                n
            })
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Camera, Intrinsics};
    use crate::dataset::Aabb;
    use crate::volume::{DenseVolume, VolumeSpace};

    fn camera(eye: Vec3, target: Vec3) -> Camera {
        Camera::look_at(Intrinsics::from_fov_x(32, 32, 0.3), eye, target, Vec3::Y)
    }

    #[test]
    fn a_narrow_frustum_keeps_the_vertices_around_its_cone_only() {
        // a 17^3 grid over [-1, 1]^3 (voxel 0.125) seen by one narrow camera on +z (half-angle
        // 0.05), looking at the centre
        let v = DenseVolume::random(17, 2, Aabb::cube(1.0), 1.0, 3);
        let cov = Coverage::new(&[Camera::look_at(Intrinsics::from_fov_x(32, 32, 0.1), Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, Vec3::Y)]);
        let seen = seen_vertices(&v.view(), &cov);
        let at = |x: usize, y: usize, z: usize| seen[(z * 17 + y) * 17 + x];
        // the axis is seen at every depth, the corners of the box at none
        assert!((0..17).all(|z| at(8, 8, z)));
        assert!(!at(0, 0, 0) && !at(16, 16, 16) && !at(0, 16, 8));
        // the cone's half-width (plus the 1-pixel margin) at the far face (depth 6) is
        // 0.3 + 0.019 world = 2.55 voxels: x = 8 + 2 inside, + 3 by the dilation, + 4 out; at the
        // near face (depth 4) 0.2 + 0.013 world = 1.7 voxels: + 1 inside, + 2 by the dilation
        assert!(at(11, 8, 0) && !at(12, 8, 0));
        assert!(at(10, 8, 16) && !at(11, 8, 16));
        let n = seen.iter().filter(|&&s| s).count();
        assert!(n > 17 * 20 && n < 17 * 17 * 17 / 4, "{n}");
    }

    #[test]
    fn camera_counts_count_the_frustums_up_to_the_cap() {
        // two narrow cameras on +z and +x looking at the centre of a 17^3 grid: the centre is in
        // both, the z axis near the +z face in the first only, a corner in neither; a cap of 1
        // stops at one
        let v = DenseVolume::random(17, 2, Aabb::cube(1.0), 1.0, 3);
        let k = Intrinsics::from_fov_x(32, 32, 0.1);
        let cov = Coverage::new(&[Camera::look_at(k, Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, Vec3::Y), Camera::look_at(k, Vec3::new(5.0, 0.0, 0.0), Vec3::ZERO, Vec3::Y)]);
        let at = |c: &[u8], x: usize, y: usize, z: usize| c[(z * 17 + y) * 17 + x];
        let counts = camera_counts(&v.view(), &cov, 8);
        assert_eq!((at(&counts, 8, 8, 8), at(&counts, 8, 8, 16), at(&counts, 0, 0, 0)), (2, 1, 0));
        let capped = camera_counts(&v.view(), &cov, 1);
        assert_eq!(at(&capped, 8, 8, 8), 1);
        // the shell penalty's factor: cap / n at the nearest vertex, n = 0 read as 1, at least 1
        let cover = crate::render::pipeline::ShellCover { res: 17, cap: 8, counts };
        assert_eq!(cover.factor([8.2, 7.9, 8.4]), 4.0);
        assert_eq!(cover.factor([8.0, 8.0, 15.6]), 8.0);
        assert_eq!(cover.factor([0.0, 0.0, 0.0]), 8.0);
        let cover = crate::render::pipeline::ShellCover { res: 17, cap: 2, counts: cover.counts };
        assert_eq!(cover.factor([8.0, 8.0, 8.0]), 1.0);
    }

    #[test]
    fn the_apex_inside_the_grid_is_seen() {
        // a camera inside a 41^3 grid over [-1, 1]^3 (voxel 0.05) at grid (20, 20, 30), looking
        // along -z: the vertices within 2.5 grid units of it are seen (and their neighbours), behind
        // it nothing else is
        let v = DenseVolume::random(41, 2, Aabb::cube(1.0), 1.0, 3);
        let cov = Coverage::new(&[camera(Vec3::new(0.0, 0.0, 0.5), Vec3::new(0.0, 0.0, -1.0))]);
        let seen = seen_vertices(&v.view(), &cov);
        let at = |x: usize, y: usize, z: usize| seen[(z * 41 + y) * 41 + x];
        assert!(at(20, 20, 30) && at(23, 20, 30) && at(20, 23, 33) && at(20, 20, 0));
        assert!(!at(24, 20, 30) && !at(20, 20, 34) && !at(0, 40, 40));
    }

    #[test]
    fn contracted_outer_layer_is_tested_by_direction() {
        // a 33^3 contracted grid over [-2, 2]^3 (inner box [-1, 1]^3): the outermost layer's
        // vertices in the camera's viewing direction are seen, those behind it are not
        let b = Aabb::cube(2.0);
        let v = DenseVolume { space: VolumeSpace::Contracted { shell: 1.0 }, ..DenseVolume::random(33, 2, b, 1.0, 3) };
        let view = v.view();
        let w = vertex_world(&view, [16, 16, 0]);
        assert!(w.is_finite() && w.z < -100.0, "{w}");
        let cov = Coverage::new(&[camera(Vec3::new(0.0, 0.0, 0.5), Vec3::new(0.0, 0.0, -1.0))]);
        let seen = seen_vertices(&view, &cov);
        let at = |x: usize, y: usize, z: usize| seen[(z * 33 + y) * 33 + x];
        assert!(at(16, 16, 0) && !at(16, 16, 32) && !at(0, 0, 0) && !at(32, 16, 16));
    }

    #[test]
    fn emptying_unseen_vertices_keeps_the_seen_ones_and_the_layout() {
        let d = DenseVolume::random(16, 2, Aabb::cube(1.0), 1.0, 5);
        let mut s = SparseVolume::full(&d, &[0.0, 0.0]);
        let empty = [0.25, -0.5];
        // seen: the vertices with x < 6
        let seen: Vec<bool> = (0..16 * 16 * 16).map(|i| i % 16 < 6).collect();
        assert_eq!(s.empty_unseen(&seen, &empty), 16 * 16 * 10);
        assert_eq!(s.brick_count(), 4 * 4 * 4);
        let mut dense = d.data.clone();
        assert_eq!(empty_unseen_dense(&mut dense, 16, &seen, &empty), 16 * 16 * 10);
        assert_eq!(s.to_dense().data, dense);
        for z in 0..16 {
            for x in 0..16 {
                let want = if x < 6 { d.data[((z * 16 + 7) * 16 + x) * 2..][..2].to_vec() } else { empty.to_vec() };
                assert_eq!(s.vertex(x, 7, z), want);
            }
        }
        // a second pass changes nothing
        assert_eq!(s.empty_unseen(&seen, &empty), 0);
    }
}
