//! Ray marching through the scene box with occupancy skipping.
//!
//! Samples sit at `t_k = t_enter + (k + jitter) dt` for `t_k < t_exit`, each standing for a segment of
//! length `dt`; samples in unoccupied cells are skipped. `dt` is tied to the voxel size of the current
//! resolution (`dt = step_per_voxel * voxel`).

use crate::camera::Ray;
use crate::dataset::Aabb;
use crate::math::ray_box::ray_box_interval;
use crate::volume::Occupancy;
use glam::Vec3;

/// One sample along a ray.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct SamplePoint {
    /// Position in grid units of the volume, `[0, R-1]^3`.
    pub p_grid: [f32; 3],
    /// Distance along the ray (world units).
    pub t: f32,
    /// Segment length (world units).
    pub delta: f32,
}

/// Fixed per-volume marching setup.
#[derive(Clone, Copy, Debug)]
pub struct Marcher<'a> {
    pub scene_box: Aabb,
    /// `(R - 1) / box size`, world -> grid units.
    pub grid_per_world: Vec3,
    pub dt: f32,
    pub occupancy: &'a Occupancy,
    /// Cap on samples per ray (guards tiny steps on long rays).
    pub max_samples: usize,
}

impl<'a> Marcher<'a> {
    pub fn new(scene_box: Aabb, res: usize, step_per_voxel: f32, occupancy: &'a Occupancy, max_samples: usize) -> Self {
        let voxel = scene_box.size().min_element() / (res - 1) as f32;
        Self { scene_box, grid_per_world: Vec3::splat((res - 1) as f32) / scene_box.size(), dt: step_per_voxel * voxel, occupancy, max_samples }
    }

    /// Append the samples of `ray` to `out` (jitter in [0, 1)); returns how many were added.
    pub fn march(&self, ray: &Ray, jitter: f32, out: &mut Vec<SamplePoint>) -> usize {
        let b = &self.scene_box;
        let Some((t0, t1)) = ray_box_interval(ray.origin.to_array(), ray.dir.to_array(), b.min.to_array(), b.max.to_array(), 0.0) else {
            return 0;
        };
        let start = out.len();
        let dt = self.dt;
        let steps = (((t1 - t0) / dt).ceil() as usize).min(self.max_samples);
        for k in 0..steps {
            let t = t0 + (k as f32 + jitter) * dt;
            if t >= t1 {
                break;
            }
            let p = ray.origin + ray.dir * t;
            if !self.occupancy.is_occupied(p) {
                continue;
            }
            let g = (p - b.min) * self.grid_per_world;
            out.push(SamplePoint { p_grid: g.to_array(), t, delta: dt });
        }
        out.len() - start
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn marches_inside_the_box_and_skips_empty_cells() {
        let b = Aabb::cube(1.0);
        let mut occ = Occupancy::full(2, b);
        let r = Ray { origin: Vec3::new(-0.5, -0.5, 5.0), dir: Vec3::NEG_Z, z_per_t: 1.0 };
        let m = Marcher::new(b, 11, 0.5, &occ, 10_000);
        let mut out = vec![];
        assert_eq!(m.march(&r, 0.5, &mut out), 20); // length 2, dt 0.1
        assert!((out[0].t - 4.05).abs() < 1e-5 && (out[0].p_grid[2] - 9.75).abs() < 1e-4);
        // empty the upper-z half (z in [0,1]) of the column x,y < 0
        let mut s = vec![1.0; 8];
        s[4] = 0.0;
        occ.update(&s, 0.0, 0.5);
        let m = Marcher::new(b, 11, 0.5, &occ, 10_000);
        out.clear();
        assert_eq!(m.march(&r, 0.5, &mut out), 10);
        assert!(out.iter().all(|s| s.t > 5.0));
        // a miss and a parallel graze add nothing / stay finite
        let miss = Ray { origin: Vec3::new(3.0, 0.0, 5.0), dir: Vec3::NEG_Z, z_per_t: 1.0 };
        assert_eq!(m.march(&miss, 0.5, &mut out), 0);
    }
}
