//! Occupancy grid for skipping empty space.
//!
//! `cells^3` cells over the scene box; each keeps a decayed running maximum of the density seen at a
//! jittered point inside it: `m <- max(decay * m, sigma)`. A cell is occupied when `m > threshold`
//! (a density, per unit length). Before the first refresh every cell is occupied (warm-up).

use crate::dataset::Aabb;
use glam::Vec3;

/// Cells per world unit at a level with `n` cells per axis over `scene_box`: `n / box size`. The
/// CPU march and its WGSL mirror (which gets these values in its uniform block) both multiply by
/// it, so they classify samples alike.
#[inline(always)]
pub fn cell_scale(scene_box: Aabb, n: usize) -> Vec3 {
    Vec3::splat(n as f32) / scene_box.size()
}

#[derive(Clone, Debug)]
pub struct Occupancy {
    pub cells: usize,
    pub scene_box: Aabb,
    /// Decayed running maximum of density per cell, index `(z cells + y) cells + x`.
    pub density: Vec<f32>,
    /// `density > threshold`, one byte per cell for fast lookup.
    pub occupied: Vec<bool>,
    /// Coarse level for skipping: blocks of `COARSE^3` cells, occupied if any cell in it is.
    pub coarse: Vec<bool>,
    pub coarse_cells: usize,
}

/// Cells per axis in one coarse block.
pub const COARSE: usize = 8;

impl Occupancy {
    /// All cells occupied (nothing known yet).
    pub fn full(cells: usize, scene_box: Aabb) -> Self {
        let n = cells * cells * cells;
        let cc = cells.div_ceil(COARSE);
        Self { cells, scene_box, density: vec![f32::INFINITY; n], occupied: vec![true; n], coarse: vec![true; cc * cc * cc], coarse_cells: cc }
    }

    /// Rebuild the coarse level from the cells.
    fn rebuild_coarse(&mut self) {
        let (c, cc) = (self.cells, self.coarse_cells);
        self.coarse.fill(false);
        for z in 0..c {
            for y in 0..c {
                for x in 0..c {
                    if self.occupied[(z * c + y) * c + x] {
                        self.coarse[((z / COARSE) * cc + y / COARSE) * cc + x / COARSE] = true;
                    }
                }
            }
        }
    }

    /// [`cell_scale`] of this grid's box.
    #[inline(always)]
    pub fn cell_scale(&self, n: usize) -> Vec3 {
        cell_scale(self.scene_box, n)
    }

    /// Integer cell coordinates of a world point at a level with `n` cells per axis (clamped):
    /// `floor((p - box min) * cell_scale(n))`.
    #[inline(always)]
    pub fn cell_coords(&self, p_in_world: Vec3, n: usize) -> [usize; 3] {
        self.cell_coords_scaled(p_in_world, self.cell_scale(n), n)
    }

    /// [`Occupancy::cell_coords`] with the scale precomputed.
    #[inline(always)]
    pub fn cell_coords_scaled(&self, p_in_world: Vec3, scale: Vec3, n: usize) -> [usize; 3] {
        let g = (p_in_world - self.scene_box.min) * scale;
        let m = (n - 1) as f32;
        [g.x.clamp(0.0, m) as usize, g.y.clamp(0.0, m) as usize, g.z.clamp(0.0, m) as usize]
    }

    /// Cell containing a world point, or `None` outside the box.
    #[inline(always)]
    pub fn cell_of(&self, p_in_world: Vec3) -> Option<usize> {
        if !self.scene_box.contains(p_in_world) {
            return None;
        }
        let [x, y, z] = self.cell_coords(p_in_world, self.cells);
        Some((z * self.cells + y) * self.cells + x)
    }

    #[inline(always)]
    pub fn is_occupied(&self, p_in_world: Vec3) -> bool {
        self.cell_of(p_in_world).is_some_and(|i| self.occupied[i])
    }

    /// World-space point `(cell + jitter) / cells` for cell `i`, `jitter in [0,1)^3`.
    pub fn cell_point(&self, i: usize, jitter: Vec3) -> Vec3 {
        let c = self.cells;
        let (x, y, z) = (i % c, (i / c) % c, i / (c * c));
        let u = (Vec3::new(x as f32, y as f32, z as f32) + jitter) / c as f32;
        self.scene_box.min + u * self.scene_box.size()
    }

    /// Fold new density estimates (one per cell) into the running maximum and re-threshold.
    pub fn update(&mut self, sigma: &[f32], decay: f32, threshold: f32) {
        assert_eq!(sigma.len(), self.density.len());
        self.update_strided(sigma, 1, 0, decay, threshold);
    }

    /// As [`Occupancy::update`] for the cells `phase, phase + stride, ...` only; `sigma[j]` belongs
    /// to cell `phase + j * stride`.
    pub fn update_strided(&mut self, sigma: &[f32], stride: usize, phase: usize, decay: f32, threshold: f32) {
        for (j, &s) in sigma.iter().enumerate() {
            let i = phase + j * stride;
            let m = &mut self.density[i];
            let prev = if m.is_finite() { *m * decay } else { 0.0 };
            *m = prev.max(s);
            self.occupied[i] = *m > threshold;
        }
        self.rebuild_coarse();
    }

    /// Number of cells `phase, phase + stride, ...`.
    pub fn strided_count(&self, stride: usize, phase: usize) -> usize {
        let n = self.density.len();
        if phase >= n { 0 } else { (n - phase).div_ceil(stride) }
    }

    /// Fraction of cells occupied.
    pub fn fraction(&self) -> f32 {
        self.occupied.iter().filter(|&&o| o).count() as f32 / self.occupied.len() as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_and_update() {
        let mut o = Occupancy::full(4, Aabb::cube(1.0));
        assert!(o.is_occupied(Vec3::ZERO));
        assert!(!o.is_occupied(Vec3::splat(1.5)));
        assert_eq!(o.cell_of(Vec3::splat(1.0)), Some(63));
        let i = o.cell_of(Vec3::new(-0.9, -0.9, -0.9)).unwrap();
        assert_eq!(i, 0);
        let mut s = vec![0.0; 64];
        s[5] = 2.0;
        o.update(&s, 0.9, 1.0);
        assert_eq!(o.fraction(), 1.0 / 64.0);
        o.update(&vec![0.0; 64], 0.4, 1.0);
        assert_eq!(o.fraction(), 0.0); // 2.0 * 0.4 = 0.8 < 1
        let p = o.cell_point(5, Vec3::splat(0.5));
        assert_eq!(o.cell_of(p), Some(5));
    }
}
