//! One training step on one scene, on all cores, deterministic for a given seed.
//!
//! 1. `TASKS` fixed tasks draw their rays (own seeded RNG), march, run forward + backward in
//!    mini-batches, accumulate renderer gradients in their own buffer and keep (sample point,
//!    feature gradient) records.
//! 2. The volume's rows (brick slots, [`crate::volume::SparseVolume`]) are split into ranges, one per
//!    worker; each worker scatters every record's corners that fall in its range (tasks in order, so
//!    sums are deterministic), then applies the TV term, then runs sparse Adam on the rows it touched.
//!    Corners in the empty slot (absent bricks) are not trained: empty space stays the empty feature.

use super::adam::{update_rows_compact, update_rows_with, AdamParams, MomentRow};
use super::config::{Loss, PixelSampling, TrainBackground, TrainConfig};
use super::scene::{SceneState, UNTOUCHED};
use crate::math::blend::{blend_premultiplied, blend_premultiplied_backward, blend_straight, AlphaBlend};
use crate::math::colour::{correct_display, correct_display_backward, COLOUR_IDENTITY, COLOUR_PARAMS};
use crate::math::composite::Composited;
use crate::render::march::Marcher;
use crate::render::pipeline::{ChunkWork, DistortionLoss};
use crate::renderer::mlp::Weights;
use crate::renderer::{GradMode, FEATURES};
use crate::volume::{in_empty_slot, Corners, FeatureField, BRICK3};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

/// Fixed number of ray tasks per step (independent of the thread count, for determinism).
pub const TASKS: usize = 8;
/// Rays per forward/backward mini-batch inside a task (keeps the working set in cache).
pub const MINI_BATCH: usize = 128;
/// Huber threshold in display units.
pub const HUBER_DELTA: f32 = 0.1;

/// Per-task buffers, kept between steps; `L` is the encoding's per-sample lookup.
#[derive(Default)]
pub struct TaskWork<L = Corners<f32>> {
    chunk: ChunkWork<f32, L>,
    pub grad: Vec<f32>,
    /// Per live sample: where its gradient goes, and the gradient.
    pub(super) recs: Vec<L>,
    pub(super) dfeat: Vec<[f32; FEATURES]>,
    /// Per row range: indices into `recs` of the samples with a corner in that range.
    buckets: Vec<Vec<u32>>,
    /// Scatter phase: rows (relative to the range) touched in the range this task's index owns,
    /// and their gradients (`cgrad[i]` belongs to `rows[i]`).
    rows: Vec<u32>,
    cgrad: Vec<[f32; FEATURES]>,
    /// Per train frame: the gradient of its colour correction (when the run learns them).
    colour_grad: Vec<[f32; COLOUR_PARAMS]>,
    loss: f64,
    mse: f64,
    marched: usize,
    /// Samples through forward and backward (those wholly in empty bricks included).
    live: usize,
}

/// What a step did.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepStats {
    /// Mean loss over rays (display space).
    pub loss: f64,
    /// Mean squared error over rays and channels (display space).
    pub mse: f64,
    pub rays: usize,
    /// Samples through the whole MLP forward and backward.
    pub live_samples: usize,
    /// Samples marched (density evaluated), including those past termination.
    pub marched_samples: usize,
    /// A volume value updated by this step is non-finite or beyond `math::VALUE_ABS_MAX`.
    pub volume_out_of_range: bool,
    /// Volume rows (vertices) the step's Adam updated.
    pub touched_rows: usize,
    /// Wall-clock seconds of the step's phases.
    pub phases: StepPhases,
}

/// Wall-clock seconds spent in each phase of a step (summed over steps by the trainer).
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct StepPhases {
    /// Drawing rays, marching, gather, MLP forward and backward, compositing, loss.
    pub rays: f64,
    /// Scattering the feature gradients into the touched rows (and the TV term).
    pub scatter: f64,
    /// Sparse Adam on the touched rows, and summing the tasks' renderer gradients.
    pub adam: f64,
}

impl std::ops::AddAssign for StepPhases {
    fn add_assign(&mut self, o: Self) {
        self.rays += o.rays;
        self.scatter += o.scatter;
        self.adam += o.adam;
    }
}

/// Loss of one ray, its squared error, and the gradients the backward needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayLoss {
    pub loss: f32,
    /// Squared display error averaged over the channels.
    pub se: f32,
    /// `dL / dp` (the premultiplied colour `sum w_i c_i`).
    pub d_rgb: [f32; 3],
    /// `dL / dT_n`.
    pub d_tn: f32,
}

impl RayLoss {
    /// This loss plus the opacity term [`opacity_loss`] of weight `w` (0: unchanged) on the ray's
    /// `opacity` against the pixel's `alpha`.
    pub fn with_opacity_term(mut self, w: f32, opacity: f32, alpha: f32) -> Self {
        if w > 0.0 {
            let (l, d) = opacity_loss(w, opacity, alpha);
            self.loss += l;
            self.d_tn += d;
        }
        self
    }
}

/// Loss of one ray on display values: the ray's premultiplied colour `out.rgb` (composited on
/// black) and opacity are blended onto the display background `bg` by `blend`
/// ([`crate::math::blend`]) and compared with the display `target` (the ground truth blended the
/// same way). MSE or Huber per channel, averaged over channels.
#[inline]
pub fn ray_loss(loss: Loss, blend: AlphaBlend, out: &Composited<f32>, bg: [f32; 3], target: [f32; 3]) -> RayLoss {
    ray_loss_corrected(loss, blend, out, bg, target, None)
}

/// [`ray_loss`] with the blended prediction passed through the image's colour correction `colour`
/// ([`crate::math::colour::correct_display`]) before the comparison; its gradient is added into
/// the correction's slot.
#[inline]
pub fn ray_loss_corrected(loss: Loss, blend: AlphaBlend, out: &Composited<f32>, bg: [f32; 3], target: [f32; 3], colour: Option<(&[f32; COLOUR_PARAMS], &mut [f32; COLOUR_PARAMS])>) -> RayLoss {
    let blended = blend_premultiplied(blend, out.rgb, out.transmittance, out.opacity, bg);
    let pred = match &colour {
        Some((c, _)) => correct_display(c, blended),
        None => blended,
    };
    let mut l = 0.0;
    let mut se = 0.0;
    let mut d = [0.0; 3];
    for k in 0..3 {
        let r = pred[k] - target[k];
        se += r * r / 3.0;
        let (lk, dk) = match loss {
            Loss::Mse => (r * r, 2.0 * r),
            Loss::Huber => {
                if r.abs() <= HUBER_DELTA {
                    (r * r, 2.0 * r)
                } else {
                    (HUBER_DELTA * (2.0 * r.abs() - HUBER_DELTA), 2.0 * HUBER_DELTA * r.signum())
                }
            }
        };
        l += lk / 3.0;
        d[k] = dk / 3.0;
    }
    let d = match colour {
        Some((c, dc)) => correct_display_backward(c, blended, d, dc),
        None => d,
    };
    let (d_rgb, d_tn) = blend_premultiplied_backward(blend, out.rgb, out.transmittance, out.opacity, bg, d);
    RayLoss { loss: l, se, d_rgb, d_tn }
}

/// For `scene` under `cfg.background`: whether each ray draws a random background, the fixed
/// background otherwise (display values), and the opacity term's weight. Opaque datasets have no
/// background to learn: their rays use the dataset's, with no opacity term.
pub fn backgrounds(scene: &SceneState, cfg: &TrainConfig) -> (bool, [f32; 3], f32) {
    if !scene.dataset.has_alpha {
        return (false, scene.dataset.background, 0.0);
    }
    match cfg.background {
        TrainBackground::Random => (true, scene.dataset.background, 0.0),
        TrainBackground::Dataset => (false, scene.dataset.background, 0.0),
        TrainBackground::Expected { mean, variance } => (false, [mean; 3], variance),
    }
}

/// `w (a - alpha)^2` on a ray's opacity `a = 1 - T_n` against the pixel's straight alpha, and its
/// derivative with respect to `T_n`: `-2 w (a - alpha)`.
pub fn opacity_loss(w: f32, opacity: f32, alpha: f32) -> (f32, f32) {
    let r = opacity - alpha;
    (w * r * r, -2.0 * w * r)
}

/// One drawn training ray: the ray, its marching jitter, display background, and the target: the
/// pixel blended onto that background in display values (by the run's [`AlphaBlend`]).
#[derive(Clone, Copy, Debug)]
pub struct DrawnRay {
    /// The train frame it comes from.
    pub frame: usize,
    pub ray: crate::camera::Ray,
    pub jitter: f32,
    pub bg: [f32; 3],
    pub target: [f32; 3],
    /// The pixel's straight alpha (1 for opaque data): the target of the opacity term of
    /// [`TrainBackground::Expected`].
    pub alpha: f32,
}

/// The generator of ray task `t` in the step with `seed`.
fn task_rng(seed: u64, t: usize) -> rand_pcg::Pcg64 {
    rand_pcg::Pcg64::seed_from_u64(seed ^ (t as u64 + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15))
}

/// A drawn training pixel, before its ray and target are built: split from [`PixelDraw::ray`] so
/// a mini-batch can draw all its pixels, prefetch their image rows, then read them.
#[derive(Clone, Copy, Debug)]
struct PixelDraw {
    frame: usize,
    i: usize,
    j: usize,
    /// Where in the pixel the ray passes (pixel units, in [0, 1)).
    u: f32,
    v: f32,
    bg: [f32; 3],
    jitter: f32,
}

/// One training pixel: a random train frame and pixel, a point in it (random, or its centre by
/// `pixel`), its background (random per ray when `random_bg`) and marching jitter.
fn draw_pixel(rng: &mut rand_pcg::Pcg64, frames: &[crate::dataset::Frame], random_bg: bool, fixed_bg: [f32; 3], pixel: PixelSampling) -> PixelDraw {
    let frame = rng.random_range(0..frames.len());
    let k = frames[frame].camera.intrinsics;
    let (i, j) = (rng.random_range(0..k.width), rng.random_range(0..k.height));
    let (u, v) = (rng.random::<f32>(), rng.random::<f32>());
    let (u, v) = match pixel {
        PixelSampling::Jitter => (u, v),
        PixelSampling::Centre => (0.5, 0.5),
    };
    let bg = if random_bg { [rng.random::<f32>(), rng.random::<f32>(), rng.random::<f32>()] } else { fixed_bg };
    PixelDraw { frame, i, j, u, v, bg, jitter: rng.random::<f32>() }
}

impl PixelDraw {
    /// The image value this draw reads (for a prefetch).
    fn pixel<'a>(&self, frames: &'a [crate::dataset::Frame]) -> &'a [f32; 4] {
        let f = &frames[self.frame];
        &f.image.pixels[self.j * f.camera.intrinsics.width + self.i]
    }

    /// The ray, and the pixel blended onto the background (display values) as the target.
    fn ray(&self, frames: &[crate::dataset::Frame], blend: AlphaBlend) -> DrawnRay {
        let ray = frames[self.frame].camera.ray_at(self.i as f32 + self.u, self.j as f32 + self.v);
        let px = *self.pixel(frames);
        let target = blend_straight(blend, [px[0], px[1], px[2]], px[3], self.bg);
        DrawnRay { frame: self.frame, ray, jitter: self.jitter, bg: self.bg, target, alpha: px[3] }
    }
}

#[cfg(test)]
fn draw_ray(rng: &mut rand_pcg::Pcg64, frames: &[crate::dataset::Frame], random_bg: bool, fixed_bg: [f32; 3], pixel: PixelSampling) -> DrawnRay {
    draw_pixel(rng, frames, random_bg, fixed_bg, pixel).ray(frames, AlphaBlend::Srgb)
}

/// The rays [`train_step`] draws for `seed`, in its order (task after task): the wgpu backend's
/// step trains on exactly the CPU's rays.
pub fn draw_rays(scene: &SceneState, cfg: &TrainConfig, seed: u64) -> Vec<DrawnRay> {
    let frames = &scene.dataset.train;
    let (random_bg, fixed_bg, _) = backgrounds(scene, cfg);
    let total_rays = cfg.rays_per_batch;
    let mut out = Vec::with_capacity(total_rays);
    for t in 0..TASKS {
        let mut rng = task_rng(seed, t);
        let n_rays = total_rays / TASKS + usize::from(t < total_rays % TASKS);
        for _ in 0..n_rays {
            out.push(draw_pixel(&mut rng, frames, random_bg, fixed_bg, cfg.pixel_sampling).ray(frames, cfg.blend));
        }
    }
    out
}

/// `buf` cut at the row bounds (`width` values per row): one mutable slice per range, range `p`
/// covering rows `bounds[p]..bounds[p+1]`.
fn split_rows<'a, T>(buf: &'a mut [T], bounds: &[usize], width: usize) -> Vec<&'a mut [T]> {
    let mut rest = &mut buf[bounds[0] * width..];
    let mut out = Vec::with_capacity(bounds.len() - 1);
    for p in 0..bounds.len() - 1 {
        let (a, b) = rest.split_at_mut((bounds[p + 1] - bounds[p]) * width);
        out.push(a);
        rest = b;
    }
    out
}

/// Scatter of row range `part` (rows `bounds[part]..bounds[part + 1]`): every task's records with a
/// corner in the range (tasks in order, so sums are deterministic) add `w_k dfeat` into a compact
/// gradient, one entry per touched row in the order rows were first touched (`rows[i]` relative to
/// the range, its gradient `cgrad[i]`); `slot` maps a row to its entry.
fn scatter_part(works: &[TaskWork], part: usize, bounds: &[usize], slot: &mut [u32], rows: &mut Vec<u32>, cgrad: &mut Vec<[f32; FEATURES]>) {
    rows.clear();
    cgrad.clear();
    let (r0, r1) = (bounds[part], bounds[part + 1]);
    for w in works {
        let bucket = &w.buckets[part];
        for (j, &i) in bucket.iter().enumerate() {
            // the slots of a record RECORDS_AHEAD ahead (the slot array spans every row of the
            // range, far beyond the caches: the loop waited on these loads)
            if let Some(&ahead) = bucket.get(j + crate::prefetch::RECORDS_AHEAD) {
                for &row in &w.recs[ahead as usize].rows {
                    crate::prefetch::prefetch(slot.as_ptr().wrapping_add((row as usize).wrapping_sub(r0)));
                }
            }
            let rec = &w.recs[i as usize];
            // a local copy: LLVM keeps the loop below scalar when it reads `d` through a
            // reference it cannot prove distinct from `cgrad`
            let d: [f32; FEATURES] = w.dfeat[i as usize];
            for k in 0..8 {
                let row = rec.rows[k] as usize;
                if row < r0 || row >= r1 {
                    continue;
                }
                let local = row - r0;
                let mut ci = slot[local];
                if ci == UNTOUCHED {
                    ci = rows.len() as u32;
                    slot[local] = ci;
                    rows.push(local as u32);
                    cgrad.push([0.0; FEATURES]);
                }
                let wk = rec.w[k];
                let dst = &mut cgrad[ci as usize];
                let mut acc = *dst;
                for c in 0..FEATURES {
                    acc[c] = wk.mul_add(d[c], acc[c]);
                }
                *dst = acc;
            }
        }
    }
}

/// Per row range: the volume values, Adam's moments (one [`MomentRow`] per row) and the
/// touched-row slots, as [`split_rows`] cuts them.
#[allow(clippy::type_complexity)]
fn range_state<'a>(scene: &'a mut SceneState, bounds: &[usize]) -> (Vec<&'a mut [f32]>, Vec<&'a mut [MomentRow<FEATURES>]>, Vec<&'a mut [u32]>) {
    let f = FEATURES;
    (split_rows(&mut scene.volume.data[..], bounds, f), split_rows(&mut scene.adam.rows[..], bounds, 1), split_rows(&mut scene.touched[..], bounds, 1))
}

/// Phase 1 of a step, for any encoding: `TASKS` tasks draw their rays (own seeded generators),
/// march them through `field`, run forward, loss and backward in mini-batches, sum their renderer
/// gradient in their own buffer (unless `mode` skips it) and keep each live sample's lookup and
/// feature gradient. `span` gives a lookup's range of trainable rows (`None`: nothing to train,
/// the record is dropped); with row ranges `bounds` (`parts + 1` bounds), each record is listed in
/// the bucket of every range its span meets.
#[allow(clippy::too_many_arguments)]
pub(super) fn ray_phase<E: FeatureField<f32>>(
    scene: &SceneState,
    field: &E,
    marcher: &Marcher,
    weights: &Weights<f32>,
    cfg: &TrainConfig,
    seed: u64,
    works: &mut [TaskWork<E::Lookup>],
    nparams: usize,
    mode: GradMode,
    bounds: &[usize],
    span: impl Fn(&E::Lookup) -> Option<(u32, u32)> + Sync,
) {
    let frames = &scene.dataset.train;
    let (random_bg, fixed_bg, opacity_weight) = backgrounds(scene, cfg);
    let colour = scene.colour.as_ref().map(|c| &c.params[..]);
    let total_rays = cfg.rays_per_batch;
    let parts = bounds.len().saturating_sub(1);
    works.par_iter_mut().enumerate().for_each(|(t, w)| {
        let mut rng = task_rng(seed, t);
        let n_rays = total_rays / TASKS + usize::from(t < total_rays % TASKS);
        w.grad.clear();
        w.grad.resize(nparams, 0.0);
        w.recs.clear();
        w.dfeat.clear();
        w.buckets.resize_with(parts, Vec::new);
        w.buckets.iter_mut().for_each(|b| b.clear());
        w.colour_grad.clear();
        if colour.is_some() {
            w.colour_grad.resize(frames.len(), [0.0; COLOUR_PARAMS]);
        }
        w.loss = 0.0;
        w.mse = 0.0;
        w.marched = 0;
        w.live = 0;
        let mut draws = Vec::with_capacity(MINI_BATCH);
        let mut targets = Vec::with_capacity(MINI_BATCH);
        let mut bgs = Vec::with_capacity(MINI_BATCH);
        let mut alphas = Vec::with_capacity(MINI_BATCH);
        let mut ray_frames = Vec::with_capacity(MINI_BATCH);
        let mut d_rgb = Vec::with_capacity(MINI_BATCH);
        let mut d_tn = Vec::with_capacity(MINI_BATCH);
        let mut done = 0;
        while done < n_rays {
            let m = MINI_BATCH.min(n_rays - done);
            let c = &mut w.chunk;
            c.clear();
            targets.clear();
            bgs.clear();
            alphas.clear();
            ray_frames.clear();
            // draw the mini-batch's pixels and prefetch them (the images are larger than the
            // caches), then build the rays and targets
            draws.clear();
            for _ in 0..m {
                let d = draw_pixel(&mut rng, frames, random_bg, fixed_bg, cfg.pixel_sampling);
                crate::prefetch::prefetch(d.pixel(frames));
                draws.push(d);
            }
            for d in &draws {
                let d = d.ray(frames, cfg.blend);
                targets.push(d.target);
                bgs.push(d.bg);
                alphas.push(d.alpha);
                ray_frames.push(d.frame);
                // composited on black: the blend with the background is the loss's
                c.push_ray(d.ray, d.jitter, [0.0; 3]);
            }
            c.forward(weights, field, marcher);
            w.marched += c.marched;
            d_rgb.clear();
            d_tn.clear();
            let s = 1.0 / total_rays as f32;
            for ((((o, tg), bg), &f), &alpha) in c.outputs.iter().zip(&targets).zip(&bgs).zip(&ray_frames).zip(&alphas) {
                let corr = colour.map(|p| (&p[f], &mut w.colour_grad[f]));
                let rl = ray_loss_corrected(cfg.loss, cfg.blend, o, *bg, *tg, corr).with_opacity_term(opacity_weight, o.opacity, alpha);
                w.loss += rl.loss as f64;
                w.mse += rl.se as f64;
                d_rgb.push(rl.d_rgb.map(|v| v * s));
                d_tn.push(rl.d_tn * s);
            }
            // (a bounded volume has no shell samples: the penalty's pass would add nothing)
            c.shell_penalty = if marcher.contraction.is_some() { cfg.shell_opacity * s } else { 0.0 };
            c.shell_cover = scene.shell_cover.clone();
            c.shell_sky_power = cfg.shell_opacity_sky_power;
            c.shell_sky_floor = cfg.shell_opacity_sky_floor;
            c.distortion = (cfg.distortion > 0.0).then(|| {
                let grid_span = (marcher.grid_per_world * marcher.scene_box.size()).max_element();
                DistortionLoss { weight: cfg.distortion * s, s_per_grid: 1.0 / grid_span, ds: cfg.step_at(scene.volume.res) / grid_span, sky: cfg.distortion_sky }
            });
            c.backward(weights, &d_rgb, &d_tn, &mut w.grad, mode);
            for (cn, d) in c.corners.iter().zip(&c.mlp.dfeat) {
                let Some((lo, hi)) = span(cn) else { continue };
                let i = w.recs.len() as u32;
                w.recs.push(*cn);
                w.dfeat.push(*d);
                for (part, bucket) in w.buckets.iter_mut().enumerate() {
                    if (hi as usize) >= bounds[part] && (lo as usize) < bounds[part + 1] {
                        bucket.push(i);
                    }
                }
            }
            w.live += c.corners.len();
            done += m;
        }
    });
}

/// The colour corrections' update and the renderer gradient, after any encoding's step: every
/// task's correction gradient (scaled per ray like the loss), summed in order, plus the pull
/// towards the identity, dense Adam over the frames; the tasks' renderer gradients summed in order
/// (unless `frozen`). Returns the step's totals with `phases` and `touched_rows`.
#[allow(clippy::too_many_arguments)]
pub(super) fn finish_step<L>(scene: &mut SceneState, cfg: &TrainConfig, lr_volume: f32, works: &[TaskWork<L>], renderer_grad: &mut [f32], frozen: bool, mut phases: StepPhases, touched_rows: usize, out_of_range: bool) -> StepStats {
    let total_rays = cfg.rays_per_batch;
    if scene.colour.is_some() && cfg.colour_correction.is_some() {
        let s = 1.0 / total_rays as f32;
        let mut g = vec![0.0f32; scene.dataset.train.len() * COLOUR_PARAMS];
        for w in works.iter() {
            for (gi, wg) in g.chunks_exact_mut(COLOUR_PARAMS).zip(&w.colour_grad) {
                for k in 0..COLOUR_PARAMS {
                    gi[k] += wg[k] * s;
                }
            }
        }
        update_colour_corrections(scene, cfg, lr_volume, g);
    }
    let t3 = std::time::Instant::now();
    if !frozen {
        renderer_grad.fill(0.0);
        for w in works.iter() {
            for (a, b) in renderer_grad.iter_mut().zip(&w.grad) {
                *a += b;
            }
        }
    }
    phases.adam += t3.elapsed().as_secs_f64();
    let mut s = StepStats { rays: total_rays, phases, touched_rows, volume_out_of_range: out_of_range, ..Default::default() };
    for w in works.iter() {
        s.loss += w.loss;
        s.mse += w.mse;
        s.live_samples += w.live;
        s.marched_samples += w.marched;
    }
    s.loss /= total_rays as f64;
    s.mse /= total_rays as f64;
    s
}

/// The colour corrections' Adam step from the loss gradient `g` (per train frame, 12 values each,
/// already scaled per ray like the loss) plus the pull towards the identity,
/// `regularisation * |c - I|^2 / frames` (any backend's step ends here).
pub(super) fn update_colour_corrections(scene: &mut SceneState, cfg: &TrainConfig, lr_volume: f32, mut g: Vec<f32>) {
    let (Some(cs), Some(cc)) = (scene.colour.as_mut(), cfg.colour_correction) else { return };
    let n = cs.params.len();
    let flat = cs.params.as_flattened_mut();
    for (i, gi) in g.iter_mut().enumerate() {
        *gi += cc.regularisation * 2.0 * (flat[i] - COLOUR_IDENTITY[i % COLOUR_PARAMS]) / n as f32;
    }
    cs.adam.update_dense(&AdamParams::default(), cc.lr * lr_volume / cfg.lr_volume, flat, &g);
}

/// One row range's share of a volume's running average: its values and the rows' last steps.
type EmaRows<'a> = Option<(&'a mut [f32], &'a mut [u32])>;

/// Run one step. `renderer_grad` receives the summed renderer gradient unless `frozen`.
#[allow(clippy::too_many_arguments)]
pub fn train_step(
    scene: &mut SceneState,
    weights: &Weights<f32>,
    cfg: &TrainConfig,
    lr_volume: f32,
    seed: u64,
    works: &mut [TaskWork],
    renderer_grad: &mut [f32],
    frozen: bool,
) -> StepStats {
    assert_eq!(works.len(), TASKS);
    scene.refresh_shell_cover(cfg);
    let res = scene.volume.res;
    let marcher = scene.marcher(cfg);
    let mode = if frozen { GradMode::Skip } else { GradMode::Accumulate };
    let nparams = renderer_grad.len();
    // row ranges: whole brick slots, the empty slot 0 in none
    let slots = scene.volume.slots();
    // more ranges than threads, so rayon balances scenes whose occupied bricks sit unevenly
    let parts = (slots - 1).clamp(1, TASKS);
    let bounds: Vec<usize> = (0..=parts).map(|p| (1 + p * (slots - 1) / parts) * BRICK3).collect();
    let bounds_ref = &bounds;
    let mut phases = StepPhases::default();
    let t0 = std::time::Instant::now();
    // 1. rays, forward, backward; rows in the empty slot take no gradient
    let span = |cn: &Corners<f32>| {
        let (lo, hi) = cn.rows.iter().filter(|&&r| !in_empty_slot(r)).fold((u32::MAX, 0), |(lo, hi), &r| (lo.min(r), hi.max(r)));
        (lo <= hi).then_some((lo, hi))
    };
    ray_phase(scene, &scene.volume.view(), &marcher, weights, cfg, seed, works, nparams, mode, &bounds, span);
    let t1 = std::time::Instant::now();
    phases.rays = (t1 - t0).as_secs_f64();
    // 2. scatter, then TV, then sparse Adam, one row range per worker; each range's gradient is a
    // compact list, one entry per touched row, in the order rows were first touched
    scene.adam.step += 1;
    let adam_step = scene.adam.step;
    let hp = AdamParams::default();
    let f = FEATURES;
    let mut bufs: Vec<(Vec<u32>, Vec<[f32; FEATURES]>)> = works.iter_mut().take(parts).map(|w| (std::mem::take(&mut w.rows), std::mem::take(&mut w.cgrad))).collect();
    let works_ref = &*works;
    let tv = cfg.tv_weight;
    let out_of_range = std::sync::atomic::AtomicBool::new(false);
    // the volume's running average (`ema_decay`), out of the scene while its rows are cut
    let mut ema = scene.ema.take();
    if let Some(e) = ema.as_mut() {
        e.advance(adam_step);
    }
    let (ema_clock, ema_parts): (Option<&crate::train::ema::EmaClock>, Vec<EmaRows>) = match ema.as_mut() {
        Some(e) => {
            let (clock, values, last) = e.parts_mut();
            (Some(clock), split_rows(values, &bounds, f).into_iter().zip(split_rows(last, &bounds, 1)).map(Some).collect())
        }
        None => (None, (0..parts).map(|_| None).collect()),
    };
    let adam_part = |data: &mut [f32], mv: &mut [MomentRow<FEATURES>], slot: &mut [u32], rows: &[u32], cgrad: &[[f32; FEATURES]], mut ema: EmaRows| {
        // divergence guard: the values just updated must stay finite and in range
        let bad = match (ema_clock, ema.as_mut()) {
            // the running average caught up and blended around each row's update, in one pass
            (Some(clock), Some((values, last))) => {
                let d = crate::train::ema::step_decay(clock, adam_step);
                let values_ptr = values.as_ptr();
                update_rows_with::<FEATURES>(
                    &hp,
                    lr_volume,
                    adam_step,
                    rows,
                    cgrad,
                    data,
                    mv,
                    |a| crate::prefetch::prefetch(values_ptr.wrapping_add(a * FEATURES)),
                    |r, before, row| crate::train::ema::around_update(clock, adam_step, d, r, before, row, values, last),
                )
            }
            _ => update_rows_compact::<FEATURES>(&hp, lr_volume, adam_step, rows, cgrad, data, mv),
        };
        if bad {
            out_of_range.store(true, std::sync::atomic::Ordering::Relaxed);
        }
        for &r in rows.iter() {
            slot[r as usize] = UNTOUCHED;
        }
    };
    if tv > 0.0 {
        // 2a. scatter
        let touched = split_rows(&mut scene.touched[..], &bounds, 1);
        touched.into_par_iter().zip(bufs.par_iter_mut()).enumerate().for_each(|(part, (slot, (rows, cgrad)))| scatter_part(works_ref, part, bounds_ref, slot, rows, cgrad));
        // 2b. TV toward the +x / +y / +z neighbours of each touched vertex (absent neighbours read
        // the empty feature)
        let vol = &scene.volume;
        let grid = vol.view();
        bufs.par_iter_mut().enumerate().for_each(|(part, (rows, cgrad))| {
            for (&r, g) in rows.iter().zip(cgrad.iter_mut()) {
                let row = bounds[part] + r as usize;
                let Some([x, y, z]) = vol.vertex_of_row(row) else { continue };
                if x >= res || y >= res || z >= res {
                    continue;
                }
                for (ok, (nx, ny, nz)) in [(x + 1 < res, (x + 1, y, z)), (y + 1 < res, (x, y + 1, z)), (z + 1 < res, (x, y, z + 1))] {
                    if ok {
                        let nb = grid.row(nx, ny, nz) as usize * f;
                        for c in 0..f {
                            g[c] += tv * 2.0 * (vol.data[row * f + c] - vol.data[nb + c]) / 3.0;
                        }
                    }
                }
            }
        });
        let t2 = std::time::Instant::now();
        phases.scatter = (t2 - t1).as_secs_f64();
        // 2c. sparse Adam on the touched rows (TV read the values, so only after every range's TV)
        let (datas, mvs, touched) = range_state(scene, &bounds);
        datas.into_par_iter().zip(mvs).zip(touched).zip(bufs.par_iter()).zip(ema_parts).for_each(|((((data, mv), slot), (rows, cgrad)), e)| adam_part(data, mv, slot, rows, cgrad, e));
        phases.adam = t2.elapsed().as_secs_f64();
    } else {
        // 2a + 2c in one pass per range: each range's rows take their Adam update right after their
        // scatter (one parallel phase less per step, and the compact gradient still in cache). The
        // phase split is each range's own scatter / Adam time, applied to the pass's wall time.
        let (datas, mvs, touched) = range_state(scene, &bounds);
        let split: (f64, f64) = datas
            .into_par_iter()
            .zip(mvs)
            .zip(touched)
            .zip(bufs.par_iter_mut())
            .zip(ema_parts)
            .enumerate()
            .map(|(part, ((((data, mv), slot), (rows, cgrad)), e))| {
                let ts = std::time::Instant::now();
                scatter_part(works_ref, part, bounds_ref, slot, rows, cgrad);
                let ta = std::time::Instant::now();
                adam_part(data, mv, slot, rows, cgrad, e);
                ((ta - ts).as_secs_f64(), ta.elapsed().as_secs_f64())
            })
            .reduce(|| (0.0, 0.0), |x, y| (x.0 + y.0, x.1 + y.1));
        let wall = t1.elapsed().as_secs_f64();
        let share = if split.0 + split.1 > 0.0 { split.0 / (split.0 + split.1) } else { 0.5 };
        phases.scatter = wall * share;
        phases.adam = wall * (1.0 - share);
    }
    scene.ema = ema;
    let touched_rows = bufs.iter().map(|(r, _)| r.len()).sum();
    for (w, (r, g)) in works.iter_mut().zip(bufs) {
        w.rows = r;
        w.cgrad = g;
    }
    finish_step(scene, cfg, lr_volume, works, renderer_grad, frozen, phases, touched_rows, out_of_range.load(std::sync::atomic::Ordering::Relaxed))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Fractional pixel coordinates of the drawn rays (projected back through the camera).
    fn drawn_pixel_fractions(pixel: PixelSampling) -> Vec<(f32, f32)> {
        use crate::camera::{Camera, Intrinsics};
        let camera = Camera { intrinsics: Intrinsics::from_fov_x(8, 6, 0.7), world_from_camera: glam::Mat4::IDENTITY };
        let image = crate::io::RgbaImage { width: 8, height: 6, pixels: vec![[0.5, 0.5, 0.5, 1.0]; 48] };
        let frames = [crate::dataset::Frame { camera, image, file: "f.png".into(), alpha_channel: false }];
        let mut rng = task_rng(7, 0);
        (0..64)
            .map(|_| {
                let d = draw_ray(&mut rng, &frames, false, [1.0; 3], pixel);
                let (u, v, _) = camera.project(d.ray.origin + 3.0 * d.ray.dir);
                (u.fract(), v.fract())
            })
            .collect()
    }

    /// `Expected { mean, variance }` against the mean loss over an explicit set of backgrounds with
    /// that mean and variance: every background corner of `{0, 1}^3` (mean 1/2, variance 1/4), and
    /// 4000 uniform draws (mean 1/2, variance 1/12, within Monte Carlo error). Loss and `d/dT_n`.
    #[test]
    fn expected_background_is_the_mean_over_backgrounds() {
        let out = Composited { rgb: [0.30, 0.12, 0.05], opacity: 0.62, depth: 0.0, transmittance: 0.38 };
        let (gt_linear, alpha) = ([0.8, 0.25, 0.1], 0.9);
        let on = |bg: [f32; 3]| ray_loss(Loss::Mse, AlphaBlend::Srgb, &out, bg, blend_straight(AlphaBlend::Srgb, gt_linear, alpha, bg));
        let expected = |mean: f32, variance: f32| {
            let rl = on([mean; 3]).with_opacity_term(variance, out.opacity, alpha);
            (rl.loss, rl.d_tn)
        };
        let corners: Vec<[f32; 3]> = (0..8).map(|m| std::array::from_fn(|k| ((m >> k) & 1) as f32)).collect();
        let mean_over = |bgs: &[[f32; 3]]| {
            let n = bgs.len() as f32;
            bgs.iter().map(|&b| on(b)).fold((0.0, 0.0), |(l, d), r| (l + r.loss / n, d + r.d_tn / n))
        };
        let (want, got) = (mean_over(&corners), expected(0.5, 0.25));
        assert!((want.0 - got.0).abs() < 1e-6 && (want.1 - got.1).abs() < 1e-6, "corners {want:?}, closed form {got:?}");
        let mut rng = task_rng(3, 0);
        let uniform: Vec<[f32; 3]> = (0..4000).map(|_| [rng.random(), rng.random(), rng.random()]).collect();
        let (want, got) = (mean_over(&uniform), expected(0.5, 1.0 / 12.0));
        assert!((want.0 - got.0).abs() < 0.03 * got.0 && (want.1 - got.1).abs() < 0.03 * got.1.abs(), "uniform {want:?}, closed form {got:?}");
        // and the opacity term is what the grey background alone misses
        assert!(on([0.5; 3]).loss < got.0);
    }

    #[test]
    fn centre_sampling_hits_pixel_centres_and_jitter_spreads() {
        for (u, v) in drawn_pixel_fractions(PixelSampling::Centre) {
            assert!((u - 0.5).abs() < 1e-3 && (v - 0.5).abs() < 1e-3, "centre ray at fraction ({u}, {v})");
        }
        let off = drawn_pixel_fractions(PixelSampling::Jitter).iter().filter(|(u, v)| (u - 0.5).abs() > 0.05 || (v - 0.5).abs() > 0.05).count();
        assert!(off > 48, "jittered rays should mostly miss the centre: {off} of 64");
    }

    /// A step on a tiny scene: 2 train views of a 16 x 12 image around the unit box.
    fn tiny_scene(cfg: &TrainConfig) -> SceneState {
        use crate::camera::{Camera, Intrinsics};
        use crate::dataset::{Aabb, Dataset, Dialect, Frame};
        let frame = |eye: glam::Vec3, k: usize| {
            let camera = Camera { intrinsics: Intrinsics::from_fov_x(16, 12, 0.9), world_from_camera: glam::Mat4::look_at_rh(eye, glam::Vec3::ZERO, glam::Vec3::Y).inverse() };
            let pixels = (0..16 * 12).map(|i| [((i * 7 + k) % 11) as f32 / 11.0, ((i * 3) % 5) as f32 / 5.0, 0.5, 1.0]).collect();
            Frame { camera, image: crate::io::RgbaImage { width: 16, height: 12, pixels }, file: format!("{k}.png").into(), alpha_channel: false }
        };
        let train = vec![frame(glam::Vec3::new(0.0, 0.5, 3.0), 0), frame(glam::Vec3::new(3.0, 0.2, 0.5), 1)];
        let b = Aabb::cube(1.0);
        let ds = Dataset { root: ".".into(), name: "tiny".into(), dialect: Dialect::NerfSynthetic, train, val: vec![], test: vec![], scene_box: b, background: [1.0; 3], has_alpha: false };
        let v = crate::volume::DenseVolume::random(9, FEATURES, b, 0.5, 4);
        SceneState::new("tiny".into(), ds, crate::volume::SparseVolume::full(&v, &[0.0; FEATURES]), cfg)
    }

    #[test]
    fn fused_scatter_adam_matches_the_separate_passes() {
        // TV at a weight too small to matter takes the three-pass path; the fused pass (TV off)
        // must update the volume the same way
        let r: crate::renderer::Renderer<f32> = crate::renderer::Renderer::init(Default::default(), 2);
        let w = Weights::new(&r);
        let mut out = vec![];
        for tv in [0.0, 1e-30] {
            let cfg = TrainConfig { tv_weight: tv, rays_per_batch: 256, ..Default::default() };
            let mut scene = tiny_scene(&cfg);
            let mut works: Vec<TaskWork> = (0..TASKS).map(|_| TaskWork::default()).collect();
            let mut grad = vec![0.0; r.params.len()];
            let mut live = 0;
            for step in 0..3 {
                live += train_step(&mut scene, &w, &cfg, 0.05, 11 + step, &mut works, &mut grad, false).live_samples;
            }
            assert!(live > 100, "too few samples: {live}");
            assert!(scene.touched.iter().all(|&t| t == UNTOUCHED), "touched slots must be reset");
            out.push((scene.volume.data, scene.adam.split().0, grad));
        }
        let (a, b) = (&out[0], &out[1]);
        let moved = a.0.iter().zip(&tiny_scene(&TrainConfig::default()).volume.data).filter(|(x, y)| x != y).count();
        assert!(moved > 100, "the steps should update the volume: {moved} values moved");
        for (x, y) in a.0.iter().zip(&b.0).chain(a.1.iter().zip(&b.1)) {
            assert!((x - y).abs() <= 1e-6 * (1.0 + x.abs()), "{x} vs {y}");
        }
        assert_eq!(a.2, b.2, "renderer gradients");
    }

    #[test]
    fn colour_corrections_learn_which_image_is_darker() {
        // frame 1 is frame 0's scene at half the exposure (linear light): its correction must
        // come out darker than frame 0's
        let cfg = TrainConfig { rays_per_batch: 512, colour_correction: Some(crate::train::config::ColourCorrection { lr: 2e-2, ..Default::default() }), ..Default::default() };
        let mut scene = tiny_scene(&cfg);
        let first = scene.dataset.train[0].image.clone();
        scene.dataset.train[1].image = crate::io::RgbaImage { pixels: first.pixels.iter().map(|p| [0, 1, 2].map(|k| crate::math::srgb::linear_to_srgb(0.5 * crate::math::srgb::srgb_to_linear(p[k])))).map(|c| [c[0], c[1], c[2], 1.0]).collect(), ..first };
        scene.dataset.train[1].camera = scene.dataset.train[0].camera;
        let r: crate::renderer::Renderer<f32> = crate::renderer::Renderer::init(Default::default(), 2);
        let w = Weights::new(&r);
        let mut works: Vec<TaskWork> = (0..TASKS).map(|_| TaskWork::default()).collect();
        let mut grad = vec![0.0; r.params.len()];
        for step in 0..200 {
            train_step(&mut scene, &w, &cfg, 0.05, 5 + step, &mut works, &mut grad, false);
        }
        let c = &scene.colour.as_ref().unwrap().params;
        let gain = |p: &[f32; COLOUR_PARAMS]| (p[0] + p[4] + p[8]) / 3.0;
        assert!(gain(&c[1]) < gain(&c[0]) - 0.1, "corrections: frame 0 gain {}, frame 1 gain {}", gain(&c[0]), gain(&c[1]));
        assert!(c.iter().flatten().all(|v| v.is_finite()));
    }

    #[test]
    fn loss_gradients_match_fd() {
        let out = |p: [f32; 3], tn: f32| Composited { rgb: p, opacity: 1.0 - tn, depth: 0.0, transmittance: tn };
        for blend in [AlphaBlend::Srgb, AlphaBlend::Linear] {
            for loss in [Loss::Mse, Loss::Huber] {
                for (pred, tn, target, bg) in [([0.3f32, 0.001, 0.5], 0.2f32, [0.25f32, 0.2, 0.1], [1.0f32; 3]), ([0.6, 0.3, 0.05], 0.35, [0.0, 0.5, 1.0], [0.2, 0.7, 0.4])] {
                    let rl = ray_loss(loss, blend, &out(pred, tn), bg, target);
                    let h = 1e-4;
                    for k in 0..3 {
                        let (mut p, mut m) = (pred, pred);
                        p[k] += h;
                        m[k] -= h;
                        let fd = (ray_loss(loss, blend, &out(p, tn), bg, target).loss - ray_loss(loss, blend, &out(m, tn), bg, target).loss) / (2.0 * h);
                        assert!((fd - rl.d_rgb[k]).abs() < 2e-2 * (1.0 + fd.abs()), "{blend:?} {loss:?} k={k}: fd {fd} vs {}", rl.d_rgb[k]);
                    }
                    let fd = (ray_loss(loss, blend, &out(pred, tn + h), bg, target).loss - ray_loss(loss, blend, &out(pred, tn - h), bg, target).loss) / (2.0 * h);
                    assert!((fd - rl.d_tn).abs() < 2e-2 * (1.0 + fd.abs()), "{blend:?} {loss:?} tn: fd {fd} vs {}", rl.d_tn);
                }
            }
        }
    }
}
