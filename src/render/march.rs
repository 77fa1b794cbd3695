//! Ray marching through the scene box with occupancy skipping.
//!
//! Samples sit at `t_k = t_enter + (k + jitter) dt` for `t_k < t_exit`, each standing for a segment of
//! length `dt`; samples in unoccupied cells are skipped. `dt` is tied to the voxel size of the current
//! resolution (`dt = step_per_voxel * voxel`). An empty block of cells is left together with the
//! whole empty cube of blocks around it that its free distance in the coarse grid
//! ([`crate::volume::Occupancy::coarse_free`], small enough to stay in the cache) guarantees, in
//! one step; in an occupied block, an empty cell likewise with the empty cube of cells around it
//! ([`crate::volume::Occupancy::free`]). The samples kept are exactly those of a plain march in
//! occupied cells (the WGSL march reaches the same set with its two-level skip: empty coarse
//! blocks, then empty cells).

use crate::camera::Ray;
use crate::dataset::Aabb;
use crate::math::contract::Contraction;
use crate::math::ray_box::ray_box_interval;
use crate::volume::{Occupancy, VolumeSpace, COARSE_BLOCK};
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
    /// A contracted volume's shell sample (beyond the inner box, not the sky sample).
    pub shell: bool,
    /// A contracted volume's sky sample (the point at infinity in the ray's direction).
    pub sky: bool,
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
    /// Contracted volumes only: where the ray is, and the shell interval it is stepping through.
    phase: Phase,
    shell_t: f32,
    shell_end: f32,
    /// The inner box's entry and exit (`None`: the ray misses it) and the far box's exit.
    inner: Option<(f32, f32)>,
    far_exit: f32,
}

/// Where a contracted march is: in the shell before the inner box, in it, in the shell after it,
/// at the sky sample, or done.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
enum Phase {
    #[default]
    ShellIn,
    Inner,
    ShellOut,
    Sky,
}

pub use crate::math::contract::SKY_STRETCH;

/// Normalised contracted radius where a contracted march ends (the far shell, where the sky
/// samples sit) for a grid of `grid_per_world` cells per world unit: half a voxel inside the outer
/// box.
pub fn far_shell_radius(grid_per_world: Vec3, c: &Contraction) -> f32 {
    let half_voxel = 0.5 * (grid_per_world.recip() / c.half()).max_element();
    1.0 + c.shell - half_voxel.min(0.5 * c.shell)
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
    /// An unbounded volume's contraction: the grid spans its outer box, samples outside the inner
    /// box step by `dt` in contracted length ([`Contraction::stretch`]), and each ray ends with
    /// one sky sample on the outer shell in its direction.
    pub contraction: Option<Contraction>,
    /// Whether a contracted march ends with the sky sample (off: only what lies at a finite
    /// distance renders, for measuring floaters against the environment).
    pub sky: bool,
    /// Contracted marches: shell samples farther than this normalised L-inf radius from the inner
    /// box's centre are left out (infinite: none).
    pub within: f32,
}

impl<'a> Marcher<'a> {
    pub fn new(scene_box: Aabb, res: usize, step_per_voxel: f32, occupancy: &'a Occupancy, max_samples: usize) -> Self {
        let voxel = scene_box.size().min_element() / (res - 1) as f32;
        Self { scene_box, grid_per_world: Vec3::splat((res - 1) as f32) / scene_box.size(), dt: step_per_voxel * voxel, occupancy, max_samples, contraction: None, sky: true, within: f32::INFINITY }
    }

    /// The marcher for a grid over `scene_box` in `space`.
    pub fn in_space(self, space: VolumeSpace) -> Self {
        Self { contraction: space.contraction(self.scene_box), ..self }
    }

    /// Normalised contracted radius of the far end of the shell march: half a voxel inside the
    /// outer box.
    pub fn far_radius(&self, c: &Contraction) -> f32 {
        far_shell_radius(self.grid_per_world, c)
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
        match self.contraction {
            None => self.start_in(&self.scene_box, ray, jitter),
            Some(c) => self.start_contracted(&c, ray, jitter),
        }
    }

    /// A contracted march: the shell from the camera (or from where the ray enters the far box) to
    /// the inner box, the inner box, the shell out to the far box, then the sky sample.
    fn start_contracted(&self, c: &Contraction, ray: &Ray, jitter: f32) -> MarchState {
        let inner_box = Aabb::new(c.inner_min, c.inner_max);
        let mut st = self.start_in(&inner_box, ray, jitter);
        let inner = (!st.done).then_some((st.t_base + st.u0, st.t_base + st.u_end));
        let r_far = crate::math::contract::uncontract_radius(self.far_radius(c), c.shell);
        let h = c.half() * r_far;
        let far = ray_box_interval(ray.origin.to_array(), ray.dir.to_array(), (c.centre() - h).to_array(), (c.centre() + h).to_array(), 0.0);
        let (far_in, far_exit) = far.unwrap_or((0.0, 0.0));
        st.done = false;
        st.inner = inner;
        st.far_exit = far_exit;
        st.shell_t = far_in;
        st.shell_end = inner.map_or(far_exit, |(t0, _)| t0);
        st.phase = Phase::ShellIn;
        if far.is_none() {
            st.phase = Phase::Sky;
        }
        st
    }

    /// The plain march through `b`.
    fn start_in(&self, b: &Aabb, ray: &Ray, jitter: f32) -> MarchState {
        let done = MarchState { base: Vec3::ZERO, u0: 0.0, u_end: 0.0, t_base: 0.0, k: 0, jitter, emitted: 0, done: true, phase: Phase::Inner, shell_t: 0.0, shell_end: 0.0, inner: None, far_exit: 0.0 };
        // The f32 interval alone serves a ray that clearly crosses the box (its chord longer than
        // a thousandth of a step, far above the two precisions' rounding, so the f64 test below
        // would find it too) from a camera clearly nearer than the far test's bound: the result
        // is the one the f64 path gives. Grazing rays, misses and far cameras take that path.
        // a camera so far that `ulp(t0)` exceeds a thousandth of a step marches from the entry point
        let far = |t0: f64| t0 * f32::EPSILON as f64 > 1e-3 * self.dt as f64;
        let plain = ray_box_interval(ray.origin.to_array(), ray.dir.to_array(), b.min.to_array(), b.max.to_array(), 0.0);
        let plain_state = |(t0, t1): (f32, f32)| MarchState { base: ray.origin, u0: t0, u_end: t1, t_base: 0.0, done: false, ..done };
        if let Some((t0, t1)) = plain {
            let clear_hit = t1 - t0 > 1e-3 * self.dt && (t1 - t0).is_finite();
            // the far test with a margin of 1/256 for the f32 rounding of `t0`
            if clear_hit && !far(t0 as f64 * (256.0 / 255.0)) {
                return plain_state((t0, t1));
            }
        }
        let f = |v: Vec3| v.as_dvec3().to_array();
        let (o, d) = (ray.origin.as_dvec3(), ray.dir.as_dvec3());
        let Some((t0, t1)) = ray_box_interval(f(ray.origin), f(ray.dir), f(b.min), f(b.max), 0.0).filter(|(a, b)| (b - a).is_finite()) else {
            return done;
        };
        if far(t0) {
            // the entry point, clamped into the box (it lies on its surface up to rounding)
            let entry = (o + d * t0).as_vec3().clamp(b.min, b.max);
            return MarchState { base: entry, u0: 0.0, u_end: (t1 - t0) as f32, t_base: t0 as f32, done: false, ..done };
        }
        plain.map_or(done, plain_state)
    }

    /// Append up to `max` further samples of the ray; sets `state.done` when the ray has left the
    /// box (or hit the per-ray cap). Marching in segments lets the caller stop at termination.
    pub fn march_segment(&self, ray: &Ray, state: &mut MarchState, max: usize, out: &mut Vec<SamplePoint>) -> usize {
        match self.contraction {
            None => self.march_box(ray, state, max, out),
            Some(c) => self.march_contracted(&c, ray, state, max, out),
        }
    }

    /// [`Marcher::march_segment`] for a contracted volume, phase after phase.
    fn march_contracted(&self, c: &Contraction, ray: &Ray, st: &mut MarchState, max: usize, out: &mut Vec<SamplePoint>) -> usize {
        let start = out.len();
        let stop_at = st.emitted.saturating_add(max);
        while !st.done && st.emitted < stop_at {
            if st.emitted >= self.max_samples {
                st.done = true;
                break;
            }
            match st.phase {
                Phase::ShellIn | Phase::ShellOut => {
                    self.march_shell(c, ray, st, stop_at.min(self.max_samples), out);
                    if st.shell_t >= st.shell_end {
                        match (st.phase, st.inner) {
                            (Phase::ShellIn, Some(_)) => st.phase = Phase::Inner,
                            _ => st.phase = Phase::Sky,
                        }
                    }
                }
                Phase::Inner => {
                    self.march_box(ray, st, stop_at - st.emitted, out);
                    if st.done && st.emitted < self.max_samples {
                        st.done = false;
                        st.phase = Phase::ShellOut;
                        // the shell takes over where the inner lattice's last segment ends: sample
                        // `k` stands for `[u0 + k dt, u0 + (k + 1) dt]`, and `K` samples fit
                        let lattice = ((st.u_end - st.u0) / self.dt - st.jitter).ceil().max(0.0);
                        st.shell_t = st.t_base + st.u0 + lattice * self.dt;
                        st.shell_end = st.far_exit;
                    }
                }
                Phase::Sky => {
                    st.done = true;
                    if !self.sky {
                        break;
                    }
                    // the point at infinity in the ray's direction, on the far shell
                    let v = ray.dir / c.half();
                    let m = v.abs().max_element();
                    if m > 0.0 && m.is_finite() {
                        let p = c.centre() + c.half() * (v / m) * self.far_radius(c);
                        if self.occupancy.is_occupied(p) {
                            let g = (p - self.scene_box.min) * self.grid_per_world;
                            out.push(SamplePoint { p_grid: g.to_array(), t: st.far_exit.max(st.shell_t), delta: SKY_STRETCH * self.dt, shell: false, sky: true });
                            st.emitted += 1;
                        }
                    }
                }
            }
        }
        out.len() - start
    }

    /// Shell samples from `st.shell_t` towards `st.shell_end`, until `stop_at` samples in all: each
    /// step is `dt` in contracted length (`dt / speed` in world units, [`Contraction::speed`], the
    /// shorter of the steps for the speed at its start and at its trial midpoint), the sample at
    /// `jitter` of the step; steps whose contracted point lies in an empty occupancy cell emit none.
    /// Radial steps grow as `r^2` (linear in disparity), tangential ones as `r`.
    fn march_shell(&self, c: &Contraction, ray: &Ray, st: &mut MarchState, stop_at: usize, out: &mut Vec<SamplePoint>) {
        let at = |t: f32| ray.origin + ray.dir * t;
        while st.shell_t < st.shell_end && st.emitted < stop_at {
            let t = st.shell_t;
            let d1 = self.dt / c.speed(at(t), ray.dir).max(1e-12);
            let d2 = self.dt / c.speed(at((t + 0.5 * d1).min(st.shell_end)), ray.dir).max(1e-12);
            let mut d = d1.min(d2).min(st.shell_end - t);
            if !(d > 0.0) || t + d <= t {
                d = st.shell_end - t; // no progress left in f32: finish the interval
            }
            st.shell_t = if st.shell_end - (t + d) < 1e-3 * d { st.shell_end } else { t + d };
            let d = st.shell_t - t;
            let ts = t + st.jitter * d;
            let pw = at(ts);
            let p = c.contract(pw);
            let r = c.radius(pw);
            if self.occupancy.is_occupied(p) && r <= self.within {
                let g = (p - self.scene_box.min) * self.grid_per_world;
                out.push(SamplePoint { p_grid: g.to_array(), t: ts, delta: d, shell: r > 1.0, sky: false });
                st.emitted += 1;
            }
        }
    }

    /// [`Marcher::march_segment`] in the box (the whole grid, or a contraction's inner box).
    fn march_box(&self, ray: &Ray, state: &mut MarchState, max: usize, out: &mut Vec<SamplePoint>) -> usize {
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
        // The first sample index past the exit of the empty cube of `cells` cells a side whose
        // lowest corner is cell `lo` (at least one step forward from sample `k`).
        let leave = |lo: Vec3, cells: f32, k: usize| -> usize {
            let te = exit(b.min + lo * cell_size, cell_size * cells);
            let next = ((te - u0) / dt - jitter).ceil();
            if next.is_finite() && next > k as f32 { next as usize } else { k + 1 }
        };
        let mut k = state.k;
        let mut u_end = u_end;
        // a bounded march keeps to the occupied cells' box: every lattice point outside it is in an
        // empty cell, so the march starts at the first one inside and ends where the ray leaves it
        // (the samples are the same; the empty space around the box costs no skips)
        if self.contraction.is_none() {
            let clip = occ.occupied_box.and_then(|(lo, hi)| ray_box_interval(base.to_array(), ray.dir.to_array(), lo.to_array(), hi.to_array(), f32::NEG_INFINITY));
            let Some((ta, tb)) = clip else {
                state.done = true;
                return 0;
            };
            let first = ((ta - u0) / dt - jitter).ceil();
            if first.is_finite() && first > k as f32 {
                k = first as usize;
            }
            u_end = u_end.min(tb);
        }
        let mut emitted = state.emitted;
        let stop_at = emitted.saturating_add(max);
        // samples short of `inside` lie in the occupied cell the last lookup found (its exit less a
        // margin far above the rounding of `p`): they need no lookup of their own
        let mut inside = f32::NEG_INFINITY;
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
            let p = base + ray.dir * u;
            if !(u < inside) {
                let c = occ.cell_coords_scaled(p, fine_scale, fine);
                // an empty block: leave the empty cube of blocks around it (in the cache-resident
                // coarse grid), as below for cells
                let db = occ.coarse_free_at(c);
                if db >= 1 {
                    let h = (db - 1) as f32;
                    let blk = c.map(|v| (v / COARSE_BLOCK) as f32);
                    let lo = Vec3::new(blk[0] - h, blk[1] - h, blk[2] - h) * COARSE_BLOCK as f32;
                    k = leave(lo, COARSE_BLOCK as f32 * (2.0 * h + 1.0), k);
                    continue;
                }
                match occ.free_at(c) {
                    // every cell within Chebyshev distance `free - 1` is empty: leave that cube
                    d @ 1.. => {
                        let h = (d - 1) as f32;
                        k = leave(Vec3::new(c[0] as f32 - h, c[1] as f32 - h, c[2] as f32 - h), 2.0 * h + 1.0, k);
                        continue;
                    }
                    0 => {
                        let lo = Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32);
                        inside = exit(b.min + lo * cell_size, cell_size) - 1e-3 * dt;
                    }
                }
            }
            let g = (p - b.min) * self.grid_per_world;
            out.push(SamplePoint { p_grid: g.to_array(), t: t_base + u, delta: dt, shell: false, sky: false });
            emitted += 1;
            k += 1;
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

    /// A contracted grid over [-1.5, 1.5]^3 (inner box [-1, 1]^3, shell 0.5) at `res`.
    fn contracted(occ: &Occupancy, res: usize) -> Marcher<'_> {
        Marcher::new(Aabb::cube(1.5), res, 0.5, occ, 100_000).in_space(VolumeSpace::Contracted { shell: 0.5 })
    }

    #[test]
    fn contracted_march_covers_the_ray_to_the_far_shell_then_the_sky() {
        let occ = Occupancy::full(8, Aabb::cube(1.5));
        let m = contracted(&occ, 65);
        let c = m.contraction.unwrap();
        for (o, d) in [(Vec3::new(0.1, 0.2, -0.3), Vec3::new(1.0, 0.3, 0.2)), (Vec3::new(0.0, -3.5, 1.0), Vec3::new(0.05, 1.0, -0.3)), (Vec3::new(2.0, 4.0, 0.5), Vec3::new(0.0, 0.0, 1.0))] {
            let ray = Ray { origin: o, dir: d.normalize(), z_per_t: 1.0 };
            let mut out = vec![];
            m.march(&ray, 0.5, &mut out);
            let (sky, shell) = out.split_last().unwrap();
            assert_eq!(sky.delta, SKY_STRETCH * m.dt, "the last sample is the sky");
            // the segments tile [0, far exit] without gaps or overlaps
            let mut t_end = 0.0f32;
            for s in shell {
                let t0 = s.t - 0.5 * s.delta;
                assert!((t0 - t_end).abs() < 2e-3 * t_end.max(1.0) + 1e-2 * m.dt, "gap at t {t_end}: next segment starts at {t0}");
                t_end = s.t + 0.5 * s.delta;
                let g = Vec3::from_array(s.p_grid);
                assert!(g.cmpge(Vec3::splat(-1e-3)).all() && g.cmple(Vec3::splat(64.001)).all(), "sample outside the grid: {g}");
            }
            let r_far = c.radius(ray.origin + ray.dir * t_end);
            let far = crate::math::contract::uncontract_radius(m.far_radius(&c), c.shell);
            assert!((r_far - far).abs() < 1e-3 * far, "the march should end at the far box: r {r_far} vs {far}");
            // consecutive samples are at most about one step apart in contracted space
            for w in shell.windows(2) {
                let (a, b) = (Vec3::from_array(w[0].p_grid), Vec3::from_array(w[1].p_grid));
                let voxels = (b - a).abs().max_element();
                assert!(voxels < 1.6 * 0.5 + 0.05, "contracted step of {voxels} voxels between t {} and {}", w[0].t, w[1].t);
            }
            // the sky sample depends on the direction only
            let mut other = vec![];
            m.march(&Ray { origin: o + Vec3::new(0.3, -0.2, 0.1), ..ray }, 0.2, &mut other);
            assert_eq!(other.last().unwrap().p_grid, sky.p_grid);
        }
        // a radial ray from the centre: about (shell voxels / step) shell samples, not thousands
        let ray = Ray { origin: Vec3::ZERO, dir: Vec3::X, z_per_t: 1.0 };
        let mut out = vec![];
        m.march(&ray, 0.5, &mut out);
        let shell = out.iter().filter(|s| s.t > 1.0 && s.delta < SKY_STRETCH * m.dt).count();
        let shell_voxels = 64.0 * (0.5 / 3.0) / 0.5; // shell width in voxels over the step
        assert!((shell as f32) < 1.3 * shell_voxels + 4.0 && (shell as f32) > 0.8 * shell_voxels, "{shell} shell samples for {shell_voxels}");
        // the inner box is marched exactly as a bounded grid of the same voxels would be
        let inner: Vec<f32> = out.iter().filter(|s| s.t <= 1.0).map(|s| s.t).collect();
        assert_eq!(inner.len(), (1.0 / m.dt).round() as usize);
    }

    #[test]
    fn contracted_march_skips_empty_shell_cells() {
        let b = Aabb::cube(1.5);
        let mut occ = Occupancy::full(12, b);
        // empty every cell but the outermost layer (the far half of the shell, and the sky) and the centre
        let sigma: Vec<f32> = (0..1728).map(|i| {
            let (x, y, z) = (i % 12, (i / 12) % 12, i / 144);
            let edge = [x, y, z].iter().any(|&v| v == 0 || v == 11);
            let centre = [x, y, z].iter().all(|&v| v == 5 || v == 6);
            if edge || centre { 1.0 } else { 0.0 }
        }).collect();
        occ.update(&sigma, 0.0, 0.5);
        let m = contracted(&occ, 49);
        let c = m.contraction.unwrap();
        let ray = Ray { origin: Vec3::new(0.0, -6.0, 0.1), dir: Vec3::Y, z_per_t: 1.0 };
        let mut out = vec![];
        m.march(&ray, 0.5, &mut out);
        assert!(!out.is_empty());
        for s in &out {
            let p = c.contract(ray.origin + ray.dir * s.t);
            assert!(s.delta == SKY_STRETCH * m.dt || occ.is_occupied(p), "a sample in an empty cell at t {}", s.t);
        }
        let full = Occupancy::full(12, b);
        let mut all = vec![];
        contracted(&full, 49).march(&ray, 0.5, &mut all);
        assert!(out.len() < all.len() / 2, "{} of {} samples kept", out.len(), all.len());
    }

    #[test]
    fn the_march_keeps_to_the_occupied_box_and_keeps_every_sample() {
        // one compact blob in a corner of the grid: most rays miss its box, others graze it
        let b = Aabb::cube(1.0);
        let n = 32;
        let mut occ = Occupancy::full(n, b);
        let blob = |i: usize| {
            let (x, y, z) = ((i % n) as f32, (i / n % n) as f32, (i / (n * n)) as f32);
            (x - 22.0).powi(2) + (y - 9.0).powi(2) + (z - 6.0).powi(2) < 16.0
        };
        let s: Vec<f32> = (0..n * n * n).map(|i| if blob(i) { 1.0 } else { 0.0 }).collect();
        occ.update(&s, 0.0, 0.5);
        let (lo, hi) = occ.occupied_box.expect("the blob is occupied");
        for (i, _) in occ.occupied.iter().enumerate().filter(|(_, &o)| o) {
            let p = occ.cell_point(i, Vec3::splat(0.5));
            assert!(p.cmpgt(lo).all() && p.cmplt(hi).all(), "cell {i} at {p} outside the box {lo}..{hi}");
        }
        assert!((hi - lo).max_element() < 1.0, "the box should be the blob's, not the grid's: {lo}..{hi}");
        let m = Marcher::new(b, 128, 0.5, &occ, 100_000);
        let mut rng = 777u64;
        let mut next = || {
            rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (rng >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
        };
        let (mut kept, mut hits) = (0, 0);
        for r in 0..2000 {
            let o = Vec3::new(next(), next(), next()).normalize() * 3.0;
            // half the rays aimed at the blob, half anywhere through the box
            let aim = if r % 2 == 0 { Vec3::new(0.39, -0.41, -0.61) + Vec3::new(next(), next(), next()) * 0.3 } else { Vec3::new(next(), next(), next()) * 0.9 };
            let ray = Ray { origin: o, dir: (aim - o).normalize(), z_per_t: 1.0 };
            let Some((got_t, want)) = march_and_plain(&m, &ray, 0.37) else { continue };
            assert_eq!(got_t, want, "ray {r}");
            kept += got_t.len();
            hits += usize::from(!got_t.is_empty());
        }
        assert!(hits > 300 && kept > 3000, "the rays should reach the blob: {hits} rays, {kept} samples");
        // nothing occupied: no box, no samples
        let mut empty = Occupancy::full(8, b);
        empty.update(&[0.0; 512], 0.0, 0.5);
        assert_eq!(empty.occupied_box, None);
        let me = Marcher::new(b, 64, 0.5, &empty, 1000);
        let mut out = vec![];
        assert_eq!(me.march(&Ray { origin: Vec3::new(0.1, 0.2, 3.0), dir: Vec3::NEG_Z, z_per_t: 1.0 }, 0.5, &mut out), 0);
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
