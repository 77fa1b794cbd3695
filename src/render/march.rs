//! Ray marching through the scene box with occupancy skipping.
//!
//! Samples sit at `t_k = t_enter + (k + jitter) dt` for `t_k < t_exit`, each standing for a segment of
//! length `dt`; samples in unoccupied cells are skipped. `dt` is tied to the voxel size of the current
//! resolution (`dt = step_per_voxel * voxel`). An empty cell is left together with the whole empty
//! cube around it that its free distance ([`crate::volume::Occupancy::free`]) guarantees, in one
//! step. The samples kept are exactly those of a plain march in occupied cells (the WGSL march
//! reaches the same set with its two-level skip: empty coarse blocks, then empty cells).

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

/// Progress of one ray's march. Samples sit at `u = u0 + (k + jitter) dt` in a local coordinate
/// along the ray, at `base + dir * u`, with `t = t_base + u`. Near the box `base` is the origin and
/// `u = t` (the plain march, which the WGSL march mirrors). For a camera so far away that `ulp(t)`
/// exceeds a thousandth of a step, `base` is the box entry point found in f64 and `u` the distance
/// from it: the old march lost 10 % of the opacity at 1e7.
#[derive(Clone, Copy, Debug)]
pub struct MarchState {
    base: Vec3,
    u0: f32,
    u_end: f32,
    t_base: f32,
    /// Next sample index along the ray.
    k: usize,
    jitter: f32,
    emitted: usize,
    pub done: bool,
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

    /// Append all samples of `ray` to `out` (jitter in [0, 1)); returns how many were added.
    pub fn march(&self, ray: &Ray, jitter: f32, out: &mut Vec<SamplePoint>) -> usize {
        let mut st = self.start(ray, jitter);
        let start = out.len();
        while !st.done {
            self.march_segment(ray, &mut st, usize::MAX, out);
        }
        out.len() - start
    }

    /// Where a ray enters and leaves the box; a ray that misses is `done` at once.
    pub fn start(&self, ray: &Ray, jitter: f32) -> MarchState {
        let b = &self.scene_box;
        let done = MarchState { base: Vec3::ZERO, u0: 0.0, u_end: 0.0, t_base: 0.0, k: 0, jitter, emitted: 0, done: true };
        let f = |v: Vec3| v.as_dvec3().to_array();
        let (o, d) = (ray.origin.as_dvec3(), ray.dir.as_dvec3());
        let Some((t0, t1)) = ray_box_interval(f(ray.origin), f(ray.dir), f(b.min), f(b.max), 0.0).filter(|(a, b)| (b - a).is_finite()) else {
            return done;
        };
        let far = t0 * f32::EPSILON as f64 > 1e-3 * self.dt as f64;
        if far {
            // the entry point, clamped into the box (it lies on its surface up to rounding)
            let entry = (o + d * t0).as_vec3().clamp(b.min, b.max);
            return MarchState { base: entry, u0: 0.0, u_end: (t1 - t0) as f32, t_base: t0 as f32, k: 0, jitter, emitted: 0, done: false };
        }
        match ray_box_interval(ray.origin.to_array(), ray.dir.to_array(), b.min.to_array(), b.max.to_array(), 0.0) {
            Some((t0, t1)) => MarchState { base: ray.origin, u0: t0, u_end: t1, t_base: 0.0, k: 0, jitter, emitted: 0, done: false },
            None => done,
        }
    }

    /// Append up to `max` further samples of the ray; sets `state.done` when the ray has left the
    /// box (or hit the per-ray cap). Marching in segments lets the caller stop at termination.
    pub fn march_segment(&self, ray: &Ray, state: &mut MarchState, max: usize, out: &mut Vec<SamplePoint>) -> usize {
        let b = &self.scene_box;
        let (u0, u_end, base, t_base, jitter) = (state.u0, state.u_end, state.base, state.t_base, state.jitter);
        let start = out.len();
        let dt = self.dt;
        let occ = self.occupancy;
        let fine = occ.cells;
        let cell_size = b.size() / fine as f32;
        let inv_dir = ray.dir.recip();
        let fine_scale = occ.cell_scale(fine);
        // Local coordinate `u` (from `base`) of the exit of the axis-aligned cell `[lo, lo + size]`
        // containing the current sample.
        let exit = |lo: Vec3, size: Vec3| -> f32 {
            let hi = lo + size;
            let mut te = f32::INFINITY;
            for a in 0..3 {
                let d = ray.dir[a];
                if d != 0.0 {
                    let plane = if d > 0.0 { hi[a] } else { lo[a] };
                    te = te.min((plane - base[a]) * inv_dir[a]);
                }
            }
            te
        };
        let mut k = state.k;
        let mut emitted = state.emitted;
        let stop_at = emitted.saturating_add(max);
        loop {
            if emitted >= self.max_samples {
                state.done = true;
                break;
            }
            if emitted >= stop_at {
                break;
            }
            let u = u0 + (k as f32 + jitter) * dt;
            if !(u < u_end) {
                state.done = true;
                break;
            }
            let t = t_base + u;
            let p = base + ray.dir * u;
            let c = occ.cell_coords_scaled(p, fine_scale, fine);
            let skip_to = match occ.free[(c[2] * fine + c[1]) * fine + c[0]] {
                0 => None,
                // every cell within Chebyshev distance `free - 1` is empty: leave that cube
                d => {
                    let h = (d - 1) as f32;
                    let lo = Vec3::new(c[0] as f32 - h, c[1] as f32 - h, c[2] as f32 - h);
                    Some(exit(b.min + lo * cell_size, cell_size * (2.0 * h + 1.0)))
                }
            };
            match skip_to {
                Some(te) => {
                    // first sample index past the empty cell's exit (at least one step forward)
                    let next = ((te - u0) / dt - jitter).ceil();
                    k = if next.is_finite() && next > k as f32 { next as usize } else { k + 1 };
                }
                None => {
                    let g = (p - b.min) * self.grid_per_world;
                    out.push(SamplePoint { p_grid: g.to_array(), t, delta: dt });
                    emitted += 1;
                    k += 1;
                }
            }
        }
        state.k = k;
        state.emitted = emitted;
        out.len() - start
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sample distances of `m`'s march of `ray` (in the box [-1, 1]^3), and those of a plain march
    /// that tests every sample's cell: `(got, want)`, or `None` when the ray misses the box.
    fn march_and_plain(m: &Marcher, ray: &Ray, jitter: f32) -> Option<(Vec<f32>, Vec<f32>)> {
        let mut got = vec![];
        m.march(ray, jitter, &mut got);
        let (t0, t1) = crate::math::ray_box::ray_box_interval(ray.origin.to_array(), ray.dir.to_array(), [-1.0; 3], [1.0; 3], 0.0)?;
        let want = (0..).map(|k| t0 + (k as f32 + jitter) * m.dt).take_while(|&t| t < t1).filter(|&t| m.occupancy.is_occupied(ray.origin + ray.dir * t)).collect();
        Some((got.iter().map(|s| s.t).collect(), want))
    }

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
        // skipping lands on exactly the samples a plain march would keep
        let mut occ2 = Occupancy::full(16, b);
        let s2: Vec<f32> = (0..16 * 16 * 16).map(|i| if (i * 7919) % 13 < 3 { 1.0 } else { 0.0 }).collect();
        occ2.update(&s2, 0.0, 0.5);
        let m2 = Marcher::new(b, 64, 0.5, &occ2, 10_000);
        for (o, d) in [(Vec3::new(-1.5, -0.3, 0.2), Vec3::new(1.0, 0.13, -0.05)), (Vec3::new(0.3, 2.0, -0.4), Vec3::new(-0.2, -1.0, 0.31))] {
            let ray = Ray { origin: o, dir: d.normalize(), z_per_t: 1.0 };
            let (got_t, want) = march_and_plain(&m2, &ray, 0.3).unwrap();
            assert_eq!(got_t, want);
        }
        // sparse occupancy (free distances up to the cap): many rays, same samples as a plain march
        let mut occ3 = Occupancy::full(32, b);
        let s3: Vec<f32> = (0..32 * 32 * 32).map(|i| if (i * 7919 + 5) % 499 == 0 { 1.0 } else { 0.0 }).collect();
        occ3.update(&s3, 0.0, 0.5);
        assert!(occ3.free.iter().any(|&d| d > 4), "the sparse grid should have large free distances");
        let m3 = Marcher::new(b, 128, 0.5, &occ3, 100_000);
        let mut rng = 12345u64;
        let mut next = || {
            rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (rng >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
        };
        let mut kept = 0;
        for _ in 0..300 {
            let o = Vec3::new(next(), next(), next()).normalize() * 3.0;
            let d = (Vec3::new(next(), next(), next()) * 0.6 - o).normalize();
            let ray = Ray { origin: o, dir: d, z_per_t: 1.0 };
            let Some((got_t, want)) = march_and_plain(&m3, &ray, 0.37) else { continue };
            assert_eq!(got_t, want);
            kept += got_t.len();
        }
        assert!(kept > 100, "the rays should cross occupied cells: {kept} samples");
        // segments concatenate to the full march
        let ray = Ray { origin: Vec3::new(-1.5, -0.3, 0.2), dir: Vec3::new(1.0, 0.13, -0.05).normalize(), z_per_t: 1.0 };
        let mut all = vec![];
        m2.march(&ray, 0.3, &mut all);
        let mut segs = vec![];
        let mut st = m2.start(&ray, 0.3);
        while !st.done {
            m2.march_segment(&ray, &mut st, 3, &mut segs);
        }
        assert_eq!(all, segs);
        let miss = Ray { origin: Vec3::new(3.0, 0.0, 5.0), dir: Vec3::NEG_Z, z_per_t: 1.0 };
        assert_eq!(m.march(&miss, 0.5, &mut out), 0);
    }
}
