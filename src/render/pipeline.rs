//! The per-chunk pipeline shared by training and rendering, generic over the scalar so the whole
//! chain (gather -> MLP -> compositing -> loss) has an f64 finite-difference test.
//!
//! A [`ChunkWork`] holds every buffer for one chunk of rays and keeps its capacity between uses, so
//! steady-state work allocates nothing per sample.

use super::composite::{composite_backward, composite_colors, scan_step_until};
use super::march::{Marcher, SamplePoint};
use crate::camera::Ray;
use crate::math::composite::Composited;
use crate::math::sh::sh_encode;
use crate::math::Real;
use crate::renderer::mlp::Weights;
use crate::renderer::{GradMode, MlpBatch, COLOR_HIDDEN, FEATURES};
use crate::volume::{Corners, FeatureField};

/// Samples marched per ray before the first termination check; each further segment doubles, up
/// to [`SEGMENT_MAX`]. Most rays end within a few samples of the first surface, so short first
/// segments waste little density work past termination; long later ones keep the batches large.
/// (Session 27: 4 against 8 made a 128³ training step's rays phase about 3 % faster, four paired
/// rounds; the samples, so the results, are the same at any length.)
pub const SEGMENT_FIRST: usize = 4;
/// The longest segment.
pub const SEGMENT_MAX: usize = 32;

/// The distortion loss's weight and its units along a ray: `s` is the path length through the
/// grid (the chord between successive samples' `p_grid`, contracted coordinates in a shell) times
/// `s_per_grid` (`1 / (R - 1)`, so the loss means the same at every resolution); each sample
/// spans `ds` (the step, in the same units). A contracted ray's sky sample is left out, or, with
/// `sky`, taken into the pair sums at its place beyond the far shell with no span of its own (as
/// mip-NeRF 360's last interval ends at the far bound).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DistortionLoss<T> {
    pub weight: T,
    pub s_per_grid: T,
    pub ds: T,
    pub sky: bool,
}

/// Training cameras per vertex of a grid (dense order `(z R + y) R + x`, counted up to `cap`): the
/// shell penalty's weight at a sample is `max(1, cap / n)` at its nearest vertex (`n = 0` counts
/// as 1).
#[derive(Clone, Debug, PartialEq)]
pub struct ShellCover {
    pub res: usize,
    pub cap: usize,
    pub counts: Vec<u8>,
}

impl ShellCover {
    /// The penalty's factor at grid point `p` (grid units).
    pub fn factor(&self, p: [f32; 3]) -> f32 {
        let r = self.res;
        let v = |x: f32| (x.round().max(0.0) as usize).min(r - 1);
        let n = self.counts[(v(p[2]) * r + v(p[1])) * r + v(p[0])].max(1) as f32;
        (self.cap as f32 / n).max(1.0)
    }
}

/// Buffers and results for one chunk of rays.
#[derive(Clone, Debug, Default)]
pub struct ChunkWork<T, L = Corners<T>> {
    /// Rays of the chunk with their jitter (in [0, 1)) and background.
    pub rays: Vec<Ray>,
    pub jitter: Vec<f32>,
    pub bg: Vec<[T; 3]>,
    /// Live samples (up to termination), ray after ray: `live_start[r]..live_start[r+1]`.
    pub points: Vec<SamplePoint>,
    /// Per live sample (matching `points`): its lookup in the encoding (for a volume, the corner
    /// rows and trilinear weights).
    pub corners: Vec<L>,
    pub live_start: Vec<u32>,
    pub mlp: MlpBatch<T>,
    pub outputs: Vec<Composited<T>>,
    /// Samples whose density was evaluated (live plus those of the last segment past termination).
    pub marched: usize,
    /// Weight of a penalty `sum_i w_i` over each ray's shell samples ([`SamplePoint::shell`]),
    /// applied by [`ChunkWork::backward`] (0: none). It moves what the photos leave ambiguous (a
    /// uniform sky) out of the shell onto the sky sample.
    pub shell_penalty: T,
    /// When set, each shell sample's penalty is `shell_penalty` times [`ShellCover::factor`].
    pub shell_cover: Option<std::sync::Arc<ShellCover>>,
    /// When positive, a ray's shell penalty is gated by `f + (1 - f) T_sky^p` (this power `p`, the
    /// floor `f` below), `T_sky` the transmittance in front of its sky sample (0 when the ray ends
    /// before it), held constant in the gradient: rays that reach the sky push what they hold in
    /// the shell onto it, rays that end on a surface are left nearly alone. With `shell_cover`
    /// the sample's penalty is `shell_penalty (gate + factor - 1)`: the coverage excess is not gated.
    pub shell_sky_power: T,
    /// The gate's floor `f`: the penalty is `shell_penalty (f + (1 - f) T_sky^p)`, so that even a
    /// ray that ends on an opaque blob in the shell pushes it a little.
    pub shell_sky_floor: T,
    /// mip-NeRF 360's distortion loss on each ray's weights ([`crate::math::distortion`]), applied
    /// by [`ChunkWork::backward`] (`None`: off).
    pub distortion: Option<DistortionLoss<T>>,
    /// March every ray to its end instead of stopping at `T < T_MIN` (for analyses that empty
    /// part of a ray and need what lies behind it; [`crate::render::needed`]).
    pub no_termination: bool,
    dist: Vec<T>,
    trans: Vec<T>,
    weight: Vec<T>,
    delta: Vec<T>,
    t: Vec<T>,
    tau_sum: Vec<T>,
    dsigma: Vec<T>,
    drgb: Vec<[T; 3]>,
}

impl<T: Real, L: Copy> ChunkWork<T, L> {
    /// Start a chunk: no rays.
    pub fn clear(&mut self) {
        self.rays.clear();
        self.jitter.clear();
        self.bg.clear();
    }

    /// Add a ray; it is marched by [`ChunkWork::forward`].
    pub fn push_ray(&mut self, ray: Ray, jitter: f32, bg: [T; 3]) {
        self.rays.push(ray);
        self.jitter.push(jitter);
        self.bg.push(bg);
    }

    pub fn ray_count(&self) -> usize {
        self.rays.len()
    }

    /// Live samples (those the MLP's colour head and backward saw).
    pub fn live_count(&self) -> usize {
        self.points.len()
    }

    /// Forward: march each ray in segments ([`SEGMENT_FIRST`] samples, doubling), evaluating features and density
    /// as it goes and stopping at `T < T_MIN`; then colour and compositing -> `outputs`.
    pub fn forward<E: FeatureField<T, Lookup = L>>(&mut self, w: &Weights<T>, grid: &E, marcher: &Marcher) {
        let rays = self.ray_count();
        self.points.clear();
        self.corners.clear();
        self.live_start.clear();
        self.live_start.push(0);
        self.trans.clear();
        self.weight.clear();
        self.delta.clear();
        self.t.clear();
        self.tau_sum.clear();
        self.marched = 0;
        let m = &mut self.mlp;
        m.truncate(0);
        let t_min = if self.no_termination { T::zero() } else { T::c(crate::math::composite::T_MIN) };
        for r in 0..rays {
            let ray = self.rays[r];
            let mut st = marcher.start(&ray, self.jitter[r]);
            let mut tau_sum = T::zero();
            let mut segment = SEGMENT_FIRST;
            while !st.done {
                let a = self.points.len();
                marcher.march_segment(&ray, &mut st, segment, &mut self.points);
                segment = (segment * 2).min(SEGMENT_MAX);
                let b = self.points.len();
                if a == b {
                    continue;
                }
                self.marched += b - a;
                self.corners.extend(self.points[a..b].iter().map(|p| grid.lookup([T::c(p.p_grid[0] as f64), T::c(p.p_grid[1] as f64), T::c(p.p_grid[2] as f64)])));
                for c in &self.corners[a..b] {
                    grid.prefetch(c);
                }
                m.feat.extend(self.corners[a..b].iter().map(|c| grid.gather::<FEATURES>(c)));
                m.ray_of.extend(std::iter::repeat_n(r as u32, b - a));
                m.density_forward_from(w, a);
                let mut end = b;
                for i in a..b {
                    let p = self.points[i];
                    let delta = T::c(p.delta as f64);
                    let Some((tr, wt, tau)) = scan_step_until(tau_sum, m.sigma[i], delta, t_min) else {
                        end = i;
                        break;
                    };
                    self.trans.push(tr);
                    self.weight.push(wt);
                    self.delta.push(delta);
                    self.t.push(T::c(p.t as f64));
                    tau_sum = tau_sum + tau;
                }
                if end < b {
                    self.points.truncate(end);
                    self.corners.truncate(end);
                    m.truncate(end);
                    break;
                }
            }
            self.tau_sum.push(tau_sum);
            self.live_start.push(self.points.len() as u32);
        }
        // colour of live samples
        m.sh.clear();
        m.sh.extend(self.rays.iter().map(|ray| sh_encode([T::c(ray.dir.x as f64), T::c(ray.dir.y as f64), T::c(ray.dir.z as f64)])));
        m.ray_bias.clear();
        // rays without live samples need no colour bias (it is per-ray work, 16 x 64 MACs)
        let starts = &self.live_start;
        m.ray_bias.extend(m.sh.iter().enumerate().map(|(r, s)| if starts[r + 1] > starts[r] { w.ray_bias(s) } else { [T::zero(); COLOR_HIDDEN] }));
        if grid.has_frames() {
            // a sample whose view frame turns reads the colour head through its own direction
            // (its own SH and colour bias row, after the rays')
            for (i, c) in self.corners.iter().enumerate() {
                if let Some(q) = grid.frame(c) {
                    let d = crate::math::frame::rotate_by_frame(q, self.rays[m.ray_of[i] as usize].dir);
                    let sh = sh_encode([T::c(d.x as f64), T::c(d.y as f64), T::c(d.z as f64)]);
                    m.ray_of[i] = m.ray_bias.len() as u32;
                    m.ray_bias.push(w.ray_bias(&sh));
                    m.sh.push(sh);
                }
            }
        }
        m.color_forward(w);
        self.outputs.clear();
        for r in 0..rays {
            let (a, b) = (self.live_start[r] as usize, self.live_start[r + 1] as usize);
            self.outputs.push(composite_colors(&self.weight[a..b], &m.rgb[a..b], &self.t[a..b], self.tau_sum[r], self.bg[r]));
        }
    }

    /// Backward from `d_rgb[r] = dL / d rgb_r` and `d_tn[r] = dL / d T_n` of ray `r` (the whole
    /// dependence on the final transmittance, background included: `<d_rgb, bg>` when the loss
    /// reads `rgb_r` alone): fills `mlp.dfeat` (per live sample, matching `points`) and the
    /// renderer gradient according to `mode`.
    pub fn backward(&mut self, w: &Weights<T>, d_rgb: &[[T; 3]], d_tn: &[T], grad: &mut [T], mode: GradMode) {
        let n = self.points.len();
        self.dsigma.resize(n, T::zero());
        self.drgb.resize(n, [T::zero(); 3]);
        let rays = self.ray_count();
        let m = &mut self.mlp;
        for r in 0..rays {
            let (a, b) = (self.live_start[r] as usize, self.live_start[r + 1] as usize);
            composite_backward(
                &m.sigma[a..b],
                &self.delta[a..b],
                &self.trans[a..b],
                &self.weight[a..b],
                &m.rgb[a..b],
                self.outputs[r].transmittance,
                d_tn[r],
                d_rgb[r],
                &mut self.dsigma[a..b],
                &mut self.drgb[a..b],
            );
            if self.shell_penalty > T::zero() {
                let pts = &self.points[a..b];
                // the penalty lambda_i sum_i w_i over shell samples: d/dw_i = lambda_i
                let gate = if self.shell_sky_power > T::zero() {
                    let t_sky = if pts.last().is_some_and(|p| p.sky) { self.trans[b - 1] } else { T::zero() };
                    crate::math::composite::sky_gate(t_sky, self.shell_sky_power, self.shell_sky_floor)
                } else {
                    T::one()
                };
                // the coverage weighting's excess `factor - 1` (what few cameras see) is not gated:
                // lambda_i = shell_penalty (gate + factor_i - 1), which is shell_penalty factor_i
                // without a gate (session 30: the gate alone left a blob where 2-3 photos look)
                let (base, cover) = (self.shell_penalty, self.shell_cover.as_deref());
                let lambda = base * gate;
                let lambda_at = |i: usize| match (pts[i].shell, cover) {
                    (false, _) => T::zero(),
                    (true, None) => lambda,
                    (true, Some(c)) => lambda + base * T::c((c.factor(pts[i].p_grid) - 1.0) as f64),
                };
                super::composite::weight_gradient_backward(&m.sigma[a..b], &self.delta[a..b], &self.trans[a..b], &self.weight[a..b], lambda_at, &mut self.dsigma[a..b]);
            }
            if let Some(d) = self.distortion {
                distortion_backward(&d, &self.points[a..b], &m.sigma[a..b], &self.delta[a..b], &self.trans[a..b], &self.weight[a..b], &mut self.dist, &mut self.dsigma[a..b]);
            }
        }
        m.backward(w, &self.dsigma, &self.drgb, grad, mode);
    }
}

/// Adds the distortion loss's `d L / d sigma` of one ray's live samples into `dsigma`; `scratch`
/// holds `s`, `ds` and `dL/dw` (3 n values).
#[allow(clippy::too_many_arguments)]
fn distortion_backward<T: Real>(d: &DistortionLoss<T>, pts: &[SamplePoint], sigma: &[T], delta: &[T], trans: &[T], weight: &[T], scratch: &mut Vec<T>, dsigma: &mut [T]) {
    // the sky sample stands at infinity: by default it takes part neither in the sums nor in the
    // gradient, so the loss gathers (and, being quadratic in the weights, thins) what a ray holds
    // at finite distances; with `d.sky` it joins the pair sums (a haze or a see-through surface in
    // front of the sky then costs w_i w_sky |s_sky - s_i|) with no span of its own
    let has_sky = pts.last().is_some_and(|p| p.sky);
    let n = pts.len() - usize::from(has_sky && !d.sky);
    if n < 2 {
        return;
    }
    scratch.clear();
    scratch.resize(3 * n, T::zero());
    let (s, rest) = scratch.split_at_mut(n);
    let (ds, g) = rest.split_at_mut(n);
    let mut at = T::zero();
    for i in 0..n {
        if i > 0 {
            let (p, q) = (pts[i - 1].p_grid, pts[i].p_grid);
            let chord = ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2)).sqrt();
            at = at + T::c(chord as f64) * d.s_per_grid;
        }
        s[i] = at;
        ds[i] = if pts[i].sky { T::zero() } else { d.ds };
    }
    crate::math::distortion::distortion_grad(&weight[..n], s, ds, g);
    super::composite::weight_gradient_backward(sigma, delta, trans, weight, |i| if i < n { d.weight * g[i] } else { T::zero() }, dsigma);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::GridView;
    use crate::dataset::Aabb;
    use crate::render::march::Marcher;
    use crate::renderer::{Renderer, RendererSpec};
    use crate::volume::{DenseVolume, Occupancy, SparseVolume};
    use glam::Vec3;

    /// The exact transpose of the gather: `grad[row_k] += w_k dfeat` for every live sample.
    fn scatter_rows(wk: &ChunkWork<f64>, len: usize) -> Vec<f64> {
        let mut g = vec![0.0; len];
        for (c, d) in wk.corners.iter().zip(&wk.mlp.dfeat) {
            for k in 0..8 {
                for ch in 0..FEATURES {
                    g[c.rows[k] as usize * FEATURES + ch] += c.w[k] * d[ch];
                }
            }
        }
        g
    }

    /// The whole pipeline for a few rays: loss = sum_r <u_r, rgb_r>; gradients w.r.t. volume values
    /// and renderer parameters against central differences, all in f64.
    #[test]
    fn whole_pipeline_gradients_match_fd_f64() {
        let res = 5;
        let b = Aabb::cube(1.0);
        let vol32 = DenseVolume::random(res, FEATURES, b, 1.0, 9);
        let vol: Vec<f64> = vol32.data.iter().map(|&v| v as f64).collect();
        let r: Renderer<f64> = Renderer::init(RendererSpec::default(), 5);
        let occ = Occupancy::full(4, b);
        let marcher = Marcher::new(b, res, 0.5, &occ, 1000);
        let rays = [
            Ray { origin: Vec3::new(0.1, 0.2, 3.0), dir: Vec3::new(0.05, -0.1, -1.0).normalize(), z_per_t: 1.0 },
            Ray { origin: Vec3::new(-3.0, 0.3, -0.2), dir: Vec3::new(1.0, 0.02, 0.1).normalize(), z_per_t: 1.0 },
            Ray { origin: Vec3::new(2.0, 2.0, 2.0), dir: Vec3::new(-1.0, -1.0, -1.0).normalize(), z_per_t: 1.0 },
        ];
        let u = [[1.0, -0.5, 0.3], [0.2, 0.9, -1.0], [-0.7, 0.1, 0.4]];
        let bg = |i: usize| [0.2, 0.5 * i as f64, 0.9];
        let setup = |work: &mut ChunkWork<f64>| {
            work.clear();
            for (i, ray) in rays.iter().enumerate() {
                work.push_ray(*ray, 0.37, bg(i));
            }
        };
        let d_tn: Vec<f64> = u.iter().enumerate().map(|(i, u)| (0..3).map(|k| u[k] * bg(i)[k]).sum()).collect();
        let loss = |r: &Renderer<f64>, vol: &[f64]| -> f64 {
            let mut wk = ChunkWork::default();
            setup(&mut wk);
            wk.forward(&Weights::new(r), &GridView::dense(vol, res, FEATURES, b), &marcher);
            wk.outputs.iter().zip(&u).map(|(o, u)| (0..3).map(|k| o.rgb[k] * u[k]).sum::<f64>()).sum()
        };
        let mut wk = ChunkWork::default();
        setup(&mut wk);
        let w = Weights::new(&r);
        wk.forward(&w, &GridView::dense(&vol, res, FEATURES, b), &marcher);
        assert!(wk.live_count() >= 20, "{}", wk.live_count());
        let mut grad = vec![0.0; r.params.len()];
        wk.backward(&w, &u, &d_tn, &mut grad, GradMode::Overwrite);
        let gvol = scatter_rows(&wk, vol.len());
        // the same rays through the brick layout of the same grid: same outputs, and the gradient
        // scattered by rows is the dense one, moved to the bricks
        let bricked = SparseVolume::full(&vol32, &[0.0; FEATURES]);
        let bvol: Vec<f64> = bricked.data.iter().map(|&v| v as f64).collect();
        let mut bk = ChunkWork::default();
        setup(&mut bk);
        bk.forward(&w, &GridView { data: &bvol, bricks: Some(&bricked.index), ..GridView::dense(&vol, res, FEATURES, b) }, &marcher);
        assert!(bk.outputs.iter().zip(&wk.outputs).all(|(a, c)| (0..3).all(|k| (a.rgb[k] - c.rgb[k]).abs() < 1e-12)));
        let mut bgrad = vec![0.0; r.params.len()];
        bk.backward(&w, &u, &d_tn, &mut bgrad, GradMode::Overwrite);
        let gb: Vec<f32> = scatter_rows(&bk, bvol.len()).iter().map(|&g| g as f32).collect();
        let gd = bricked.rows_to_dense(&gb);
        assert!(gd.iter().zip(&gvol).all(|(a, c)| (*a as f64 - c).abs() < 1e-6 * (1.0 + c.abs())));
        let h = 1e-6;
        let mut checked = 0;
        for idx in (0..vol.len()).step_by(37) {
            let mut vp = vol.clone();
            vp[idx] += h;
            let mut vm = vol.clone();
            vm[idx] -= h;
            let fd = (loss(&r, &vp) - loss(&r, &vm)) / (2.0 * h);
            assert!((fd - gvol[idx]).abs() < 1e-6 * (1.0 + fd.abs()), "vol[{idx}]: fd {fd} vs {}", gvol[idx]);
            checked += (fd != 0.0) as usize;
        }
        assert!(checked > 10, "only {checked} volume entries influence the loss");
        for idx in (0..r.params.len()).step_by(53) {
            let mut rp = r.clone();
            rp.params[idx] += h;
            let mut rm = r.clone();
            rm.params[idx] -= h;
            let fd = (loss(&rp, &vol) - loss(&rm, &vol)) / (2.0 * h);
            assert!((fd - grad[idx]).abs() < 1e-6 * (1.0 + fd.abs()), "param[{idx}]: fd {fd} vs {}", grad[idx]);
        }
    }

    /// The shell penalty's sky gate scales each ray's penalty gradient by `f + (1 - f) T_sky^p`
    /// (`T_sky` held constant): on a contracted volume, the gated pass's `dL/dsigma` is the
    /// ungated one's times that factor, ray by ray; a ray that ends before the sky keeps the floor.
    #[test]
    fn the_sky_gate_scales_each_rays_shell_penalty() {
        let res = 9;
        let b = Aabb::cube(1.0);
        let mut vol32 = DenseVolume::random(res, FEATURES, b, 1.0, 4);
        // a feature that grows along x, so that the rays' transmittance to the sky differs
        for z in 0..res {
            for y in 0..res {
                for x in 0..res {
                    vol32.data[crate::volume::vertex_index(res, FEATURES, x, y, z, 0)] += 3.0 * (x as f32 / (res - 1) as f32 - 0.5);
                }
            }
        }
        let vol: Vec<f64> = vol32.data.iter().map(|&v| v as f64).collect();
        let mut r: Renderer<f64> = Renderer::init(RendererSpec::default(), 5);
        r.params[crate::renderer::Layout::new().b2.start] = -3.0;
        let occ = Occupancy::full(4, b);
        let space = crate::volume::VolumeSpace::Contracted { shell: 1.0 };
        let marcher = Marcher::new(b, res, 0.5, &occ, 4096).in_space(space);
        let w = Weights::new(&r);
        let rays: Vec<Ray> = (0..12)
            .map(|k| {
                let a = k as f32 * 0.5;
                let o = Vec3::new(3.0 * a.cos(), 3.0 * a.sin(), 0.4 * (k as f32 - 6.0) / 6.0);
                Ray { origin: o, dir: (Vec3::new(0.2, -0.1, 0.3) - o).normalize(), z_per_t: 1.0 }
            })
            .collect();
        let run = |penalty: f64, power: f64, floor: f64| {
            let mut wk = ChunkWork::<f64>::default();
            for ray in &rays {
                wk.push_ray(*ray, 0.37, [0.0; 3]);
            }
            wk.forward(&w, &GridView { space, ..GridView::dense(&vol, res, FEATURES, b) }, &marcher);
            (wk.shell_penalty, wk.shell_sky_power, wk.shell_sky_floor) = (penalty, power, floor);
            let zeros = vec![[0.0; 3]; rays.len()];
            let mut grad = vec![0.0; r.params.len()];
            wk.backward(&w, &zeros, &vec![0.0; rays.len()], &mut grad, GradMode::Overwrite);
            wk
        };
        let plain = run(0.05, 0.0, 0.0);
        let (p, f) = (8.0, 0.1);
        let gated = run(0.05, p, f);
        let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
        for ray in 0..rays.len() {
            let (a, e) = (plain.live_start[ray] as usize, plain.live_start[ray + 1] as usize);
            let pts = &plain.points[a..e];
            let t_sky = if pts.last().is_some_and(|q| q.sky) { plain.trans[e - 1] } else { 0.0 };
            let gate = f + (1.0 - f) * t_sky.powf(p);
            (lo, hi) = (lo.min(gate), hi.max(gate));
            for i in a..e {
                let (x, y) = (plain.dsigma[i], gated.dsigma[i]);
                assert!((y - gate * x).abs() <= 1e-12 * (1.0 + x.abs()), "ray {ray} sample {i}: gated {y}, plain {x}, gate {gate}");
            }
        }
        assert!(hi - lo > 0.1, "the rays' gates should differ: {lo} to {hi}");
        assert!(plain.dsigma.iter().any(|&d| d != 0.0), "the penalty has a gradient");
    }
}
