//! What the training photos need of a volume, group by group.
//!
//! A floater that the photos leave ambiguous (a sky-coloured blob in front of the sky, seen by a
//! few cameras) takes weight on training rays without changing their colour: emptying it costs
//! them nothing. A surface the photos show does change them. For every group of `g³` vertices
//! ([`NeedOptions::group`]) that training rays give weight, this traces the training
//! rays once, to their ends (past the transmittance at which renders stop, so that what an emptied
//! group lets through is known), and composites each ray again without the group's samples, in
//! two contexts:
//!
//! - **alone**: every other sample kept, `ΔE_alone = E(without g) − E(all)`;
//! - **restored**: every other candidate group on the ray emptied, `ΔE_restore = E(none) −
//!   E(only g)`. This keeps a soft surface spread over several groups, which each alone could
//!   leave to the others.
//!
//! `E` is the squared error of the ray's display colour against its photo, summed over the three
//! channels (sRGB values in [0, 1], blended onto `bg` as the training targets are). A group is
//! **unneeded** when both sums over its rays are at most `tolerance` times the weight `Σ w` those
//! rays gave it (`w_i = T_i α_i` of its samples in the full composite). The sky sample of a
//! contracted volume belongs to no group, and the groups holding the grid's outermost vertices
//! (which the sky sample reads) are never emptied. Groups no training ray gives weight (inside
//! opaque objects) are left as they are. [`verify`] then measures what emptying the chosen groups
//! really does to the rays (emptying vertices also changes the trilinear features of neighbouring
//! cells, which the prediction does not see), so a caller can bring back the groups it hurt
//! ([`clean`] does, for up to [`VERIFY_ROUNDS`] rounds per pass).

use super::march::SamplePoint;
use super::pipeline::ChunkWork;
use crate::dataset::Frame;
use crate::math::blend::{blend_premultiplied, blend_straight, AlphaBlend};
use crate::math::composite::{alpha_from_tau, composite_alpha_without, optical_depth};
use crate::renderer::mlp::Weights;
use crate::volume::{GridView, Occupancy, Volume};
use rayon::prelude::*;

/// How [`assess`] traces and decides.
#[derive(Clone, Copy, Debug)]
pub struct NeedOptions {
    /// Unneeded when emptying a group raises its rays' squared error by at most this much per unit
    /// of weight they gave it, alone and restored (default `3 (2/255)²`: two 8-bit levels per
    /// channel).
    pub tolerance: f32,
    /// Trace every `stride`-th pixel along each image axis (1: every pixel).
    pub stride: usize,
    /// Vertices per axis of a group (4: a brick's footprint).
    pub group: usize,
    /// Only groups in a contracted volume's shell are candidates (the inner box is kept).
    pub shell_only: bool,
    /// Marching step in voxels (as the renders use).
    pub step_per_voxel: f32,
    pub blend: AlphaBlend,
    /// Display background the photos' alpha is blended onto.
    pub bg: [f32; 3],
}

impl Default for NeedOptions {
    fn default() -> Self {
        Self { tolerance: 3.0 * (2.0f32 / 255.0).powi(2), stride: 1, group: 4, shell_only: false, step_per_voxel: super::DEFAULT_STEP_PER_VOXEL, blend: AlphaBlend::Srgb, bg: [1.0; 3] }
    }
}

/// Sums over the training rays that gave a group weight.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GroupNeed {
    /// `Σ w` of the group's samples.
    pub weight: f64,
    /// `Σ ΔE_alone`.
    pub alone: f64,
    /// `Σ ΔE_restore` (of the last restore pass; 0 before one).
    pub restore: f64,
    pub rays: u32,
}

impl GroupNeed {
    fn add(&mut self, o: &GroupNeed) {
        self.weight += o.weight;
        self.alone += o.alone;
        self.restore += o.restore;
        self.rays += o.rays;
    }

    /// Whether the photos do without the group (see the module docs).
    pub fn unneeded(&self, tolerance: f32) -> bool {
        let t = tolerance as f64 * self.weight;
        self.weight > 0.0 && self.alone <= t && self.restore <= t
    }
}

/// Per group (`groups_per_axis³`, index `(z n + y) n + x`), what the training rays say.
#[derive(Clone, Debug)]
pub struct NeedMap {
    /// Vertices per axis of a group.
    pub group: usize,
    pub groups_per_axis: usize,
    pub groups: Vec<GroupNeed>,
    /// Per group: unneeded (emptied by [`NeedMap::keep_mask`]).
    pub drop: Vec<bool>,
    /// Restore passes run.
    pub restore_passes: usize,
    /// Rays traced, and the sum of their squared errors `E(all)`.
    pub rays: u64,
    pub sse: f64,
}

impl NeedMap {
    /// Per vertex of a grid of `res` vertices per axis (dense order): whether it is kept (false in
    /// unneeded groups).
    pub fn keep_mask(&self, res: usize) -> Vec<bool> {
        let (n, drop) = (self.groups_per_axis, &self.drop);
        let gs = self.group;
        (0..res * res * res).into_par_iter().with_min_len(4096).map(|i| !drop[((i / (res * res) / gs) * n + (i / res) % res / gs) * n + (i % res) / gs]).collect()
    }

    /// Groups the rays gave weight, and how many of those are unneeded.
    pub fn counts(&self) -> (usize, usize) {
        let weighted = self.groups.iter().filter(|g| g.weight > 0.0).count();
        (weighted, self.drop.iter().filter(|&&d| d).count())
    }
}

/// Group of a sample: that of its nearest vertex (`None`: the sky sample, outside the candidates,
/// or a group `protected` marks).
#[inline]
fn group_of(p: &SamplePoint, gs: usize, n: usize, shell_only: bool, protected: &[bool]) -> Option<u32> {
    if p.sky || (shell_only && !p.shell) {
        return None;
    }
    let g = p.p_grid.map(|v| ((v.max(0.0).round() as usize) / gs).min(n - 1));
    let g = ((g[2] * n + g[1]) * n + g[0]) as u32;
    (!protected[g as usize]).then_some(g)
}

/// Groups never emptied: for a contracted volume, those holding the grid's two outermost vertex
/// layers, which the sky sample of every ray reads (the sky at infinity).
fn protected_groups(volume: &GridView<'_, f32>, gs: usize) -> Vec<bool> {
    let (r, n) = (volume.res, volume.res.div_ceil(gs));
    let contracted = volume.space.contraction(volume.scene_box).is_some();
    let edge = |b: usize| b * gs <= 1 || (b + 1) * gs >= r - 2;
    (0..n * n * n).map(|i| contracted && (edge(i % n) || edge((i / n) % n) || edge(i / (n * n)))).collect()
}

/// Squared error (summed over channels) of a ray's display colour `premultiplied p`, final
/// transmittance `tn`, against the display target `y`.
#[inline]
fn ray_error(blend: AlphaBlend, p: [f32; 3], tn: f32, bg: [f32; 3], y: [f32; 3]) -> f64 {
    let d = blend_premultiplied(blend, p, tn, 1.0 - tn, bg);
    (0..3).map(|k| ((d[k] - y[k]) as f64).powi(2)).sum()
}

/// One traced training ray, as the passes read it.
struct TracedRay<'a> {
    /// Per sample: opacity, linear colour, group.
    alpha: &'a [f32],
    rgb: &'a [[f32; 3]],
    gid: &'a [Option<u32>],
    /// The ray's groups (first appearance order) with their weights `Σ T_i α_i` in the full composite.
    groups: &'a [(u32, f64)],
    /// Display target.
    y: [f32; 3],
}

impl TracedRay<'_> {
    /// Error of the ray composited without the samples `skip` says.
    fn error_without(&self, blend: AlphaBlend, bg: [f32; 3], skip: impl Fn(usize) -> bool) -> f64 {
        let (p, t) = composite_alpha_without(self.alpha, self.rgb, skip);
        ray_error(blend, p, t, bg, self.y)
    }
}

/// What tracing needs besides the volume: the renderer, the training views and the options, with
/// the row list and the protected groups they give.
struct Tracing<'a> {
    weights: &'a Weights<f32>,
    frames: &'a [Frame],
    opts: &'a NeedOptions,
    /// `(frame, pixel row)` of every traced row.
    rows: Vec<(usize, usize)>,
    protected: Vec<bool>,
    groups_per_axis: usize,
}

impl<'a> Tracing<'a> {
    fn new(volume: &GridView<'_, f32>, weights: &'a Weights<f32>, frames: &'a [Frame], opts: &'a NeedOptions) -> Self {
        let stride = opts.stride.max(1);
        let rows = frames.iter().enumerate().flat_map(|(f, fr)| (0..fr.camera.intrinsics.height).step_by(stride).map(move |j| (f, j))).collect();
        Self { weights, frames, opts, rows, protected: protected_groups(volume, opts.group), groups_per_axis: volume.res.div_ceil(opts.group) }
    }

    /// Push the rays of `rows` (every `stride`-th pixel) into each of `works`; their display
    /// targets into `targets`.
    fn push_rays(&self, rows: &[(usize, usize)], works: &mut [&mut ChunkWork<f32>], targets: &mut Vec<[f32; 3]>) {
        targets.clear();
        for w in works.iter_mut() {
            w.clear();
        }
        for &(f, j) in rows {
            let fr = &self.frames[f];
            let width = fr.camera.intrinsics.width;
            for i in (0..width).step_by(self.opts.stride.max(1)) {
                let px = fr.image.pixels[j * width + i];
                targets.push(blend_straight(self.opts.blend, [px[0], px[1], px[2]], px[3], self.opts.bg));
                for w in works.iter_mut() {
                    w.push_ray(fr.camera.pixel_ray(i, j), 0.5, [0.0; 3]);
                }
            }
        }
    }

    /// Ray `r` of a forward `work`: its samples' opacities and groups, and the ray's groups with
    /// their weights.
    fn samples(&self, work: &ChunkWork<f32>, r: usize, alpha: &mut Vec<f32>, gid: &mut Vec<Option<u32>>, groups: &mut Vec<(u32, f64)>) {
        let (a, b) = (work.live_start[r] as usize, work.live_start[r + 1] as usize);
        alpha.clear();
        alpha.extend((a..b).map(|i| alpha_from_tau(optical_depth(work.mlp.sigma[i], work.points[i].delta))));
        gid.clear();
        gid.extend(work.points[a..b].iter().map(|p| group_of(p, self.opts.group, self.groups_per_axis, self.opts.shell_only, &self.protected)));
        groups.clear();
        let mut t = 1.0f32;
        for (k, g) in gid.iter().enumerate() {
            let w = t * alpha[k];
            t *= 1.0 - alpha[k];
            if let Some(g) = *g {
                match groups.iter_mut().find(|(h, _)| *h == g) {
                    Some(e) => e.1 += w as f64,
                    None => groups.push((g, w as f64)),
                }
            }
        }
    }

    /// Trace the training rays through `volume` to their ends (past where renders stop) and fold
    /// each into per-thread sums.
    fn fold<A: Send>(&self, volume: &GridView<'_, f32>, occupancy: &Occupancy, init: impl Fn() -> A + Sync + Send, fold: impl Fn(&mut A, &TracedRay) + Sync + Send, reduce: impl Fn(A, A) -> A + Sync + Send) -> A {
        let ro = super::RenderOptions { step_per_voxel: self.opts.step_per_voxel, ..Default::default() };
        let marcher = ro.marcher(volume, occupancy, 1.0);
        self.rows
            .par_chunks(8)
            .fold(
                || (init(), ChunkWork::<f32>::default(), Vec::new(), (Vec::new(), Vec::new(), Vec::new())),
                |(mut acc, mut work, mut targets, (mut alpha, mut gid, mut groups)), chunk| {
                    self.push_rays(chunk, &mut [&mut work], &mut targets);
                    work.no_termination = true;
                    work.forward(self.weights, volume, &marcher);
                    for (r, y) in targets.iter().enumerate() {
                        self.samples(&work, r, &mut alpha, &mut gid, &mut groups);
                        let (a, b) = (work.live_start[r] as usize, work.live_start[r + 1] as usize);
                        fold(&mut acc, &TracedRay { alpha: &alpha, rgb: &work.mlp.rgb[a..b], gid: &gid, groups: &groups, y: *y });
                    }
                    (acc, work, targets, (alpha, gid, groups))
                },
            )
            .map(|(acc, ..)| acc)
            .reduce(&init, reduce)
    }
}

/// What emptying the groups `drop` marks really did ([`verify`]).
#[derive(Clone, Debug)]
pub struct Verified {
    /// Per group: `(Σ weight, Σ share of the rise)` over the rays it was dropped on.
    pub groups: Vec<(f64, f64)>,
    /// Rays rendered, and the sum of their squared errors through the emptied volume.
    pub rays: u64,
    pub sse: f64,
}

/// The real cost of emptying the groups `drop` marks: the training rays rendered through `volume`
/// and through `cleaned` (the same volume with those groups emptied, and its occupancy); each
/// ray's rise in squared error `E(cleaned) − E(volume)` is shared among the dropped groups on it
/// by their weights in `volume`'s composite.
#[allow(clippy::too_many_arguments)]
pub fn verify(volume: &GridView<'_, f32>, occupancy: &Occupancy, cleaned: &GridView<'_, f32>, cleaned_occupancy: &Occupancy, weights: &Weights<f32>, frames: &[Frame], opts: &NeedOptions, drop: &[bool]) -> Verified {
    let tr = Tracing::new(volume, weights, frames, opts);
    let n = tr.groups_per_axis;
    let ro = super::RenderOptions { step_per_voxel: opts.step_per_voxel, ..Default::default() };
    let (m0, m1) = (ro.marcher(volume, occupancy, 1.0), ro.marcher(cleaned, cleaned_occupancy, 1.0));
    let (blend, bg) = (opts.blend, opts.bg);
    let init = || Verified { groups: vec![(0.0, 0.0); n * n * n], rays: 0, sse: 0.0 };
    tr.rows
        .par_chunks(8)
        .fold(
            || (init(), ChunkWork::<f32>::default(), ChunkWork::<f32>::default(), Vec::new(), (Vec::new(), Vec::new(), Vec::new())),
            |(mut acc, mut w0, mut w1, mut targets, (mut alpha, mut gid, mut groups)), chunk| {
                tr.push_rays(chunk, &mut [&mut w0, &mut w1], &mut targets);
                w0.forward(weights, volume, &m0);
                w1.forward(weights, cleaned, &m1);
                for (r, y) in targets.iter().enumerate() {
                    let err = |o: &crate::math::composite::Composited<f32>| ray_error(blend, o.rgb, o.transmittance, bg, *y);
                    let (e0, e1) = (err(&w0.outputs[r]), err(&w1.outputs[r]));
                    acc.rays += 1;
                    acc.sse += e1;
                    tr.samples(&w0, r, &mut alpha, &mut gid, &mut groups);
                    let dropped = || groups.iter().filter(|(g, _)| drop[*g as usize]);
                    let total: f64 = dropped().map(|(_, w)| w).sum();
                    if total <= 0.0 {
                        continue;
                    }
                    for &(g, w) in dropped() {
                        let e = &mut acc.groups[g as usize];
                        e.0 += w;
                        e.1 += (e1 - e0) * w / total;
                    }
                }
                (acc, w0, w1, targets, (alpha, gid, groups))
            },
        )
        .map(|(acc, ..)| acc)
        .reduce(init, |mut a, b| {
            for (x, y) in a.groups.iter_mut().zip(&b.groups) {
                x.0 += y.0;
                x.1 += y.1;
            }
            Verified { groups: a.groups, rays: a.rays + b.rays, sse: a.sse + b.sse }
        })
}

/// Training rays traced and the sum of their squared errors, with the groups `drop` marks left
/// out of each ray's composite (none: the volume as it is).
pub fn training_error(volume: &GridView<'_, f32>, weights: &Weights<f32>, occupancy: &Occupancy, frames: &[Frame], opts: &NeedOptions, drop: Option<&[bool]>) -> (u64, f64) {
    let (blend, bg) = (opts.blend, opts.bg);
    let gone = |g: &Option<u32>| drop.is_some_and(|d| g.is_some_and(|g| d[g as usize]));
    Tracing::new(volume, weights, frames, opts).fold(
        volume,
        occupancy,
        || (0u64, 0f64),
        |acc, ray| {
            acc.0 += 1;
            acc.1 += ray.error_without(blend, bg, |k| gone(&ray.gid[k]));
        },
        |a, b| (a.0 + b.0, a.1 + b.1),
    )
}

fn add_maps(mut a: (Vec<GroupNeed>, u64, f64), b: (Vec<GroupNeed>, u64, f64)) -> (Vec<GroupNeed>, u64, f64) {
    for (x, y) in a.0.iter_mut().zip(&b.0) {
        x.add(y);
    }
    (a.0, a.1 + b.1, a.2 + b.2)
}

/// Most restore passes [`assess`] runs.
pub const RESTORE_PASSES: usize = 4;

/// Trace the training `frames` through `volume` and decide, per group, whether the photos need it
/// (module docs): the alone pass, then restore passes until none restores a group.
pub fn assess(volume: &GridView<'_, f32>, weights: &Weights<f32>, occupancy: &Occupancy, frames: &[Frame], opts: &NeedOptions) -> NeedMap {
    let tr = Tracing::new(volume, weights, frames, opts);
    let n = tr.groups_per_axis;
    let (blend, bg, tol) = (opts.blend, opts.bg, opts.tolerance);
    let empty = || (vec![GroupNeed::default(); n * n * n], 0u64, 0f64);
    // the alone pass
    let (mut groups, rays, sse) = tr.fold(
        volume,
        occupancy,
        empty,
        |acc, ray| {
            let e_all = ray.error_without(blend, bg, |_| false);
            acc.1 += 1;
            acc.2 += e_all;
            for &(g, w) in ray.groups.iter().filter(|(_, w)| *w > 0.0) {
                let e = &mut acc.0[g as usize];
                e.weight += w;
                e.alone += ray.error_without(blend, bg, |k| ray.gid[k] == Some(g)) - e_all;
                e.rays += 1;
            }
        },
        add_maps,
    );
    let mut drop: Vec<bool> = groups.iter().map(|g| g.unneeded(tol)).collect();
    // restore passes: with every dropped group of a ray emptied, what bringing one back gains (a
    // dropped group's rays are the alone pass's, so its weight there is its weight here)
    let mut passes = 0;
    while passes < RESTORE_PASSES {
        passes += 1;
        let dropped = &drop;
        let (gain, _, _) = tr.fold(
            volume,
            occupancy,
            empty,
            |acc, ray| {
                let gone = |k: usize| ray.gid[k].is_some_and(|g| dropped[g as usize]);
                if !(0..ray.gid.len()).any(gone) {
                    return;
                }
                let e_gone = ray.error_without(blend, bg, gone);
                for &(g, w) in ray.groups.iter().filter(|(g, w)| *w > 0.0 && dropped[*g as usize]) {
                    let e = &mut acc.0[g as usize];
                    e.weight += w;
                    e.restore += e_gone - ray.error_without(blend, bg, |k| gone(k) && ray.gid[k] != Some(g));
                }
            },
            add_maps,
        );
        let mut restored = 0;
        for (i, g) in gain.iter().enumerate() {
            if !drop[i] {
                continue;
            }
            groups[i].restore = g.restore;
            if !groups[i].unneeded(tol) {
                drop[i] = false;
                restored += 1;
            }
        }
        if restored == 0 {
            break;
        }
    }
    NeedMap { group: opts.group, groups_per_axis: n, groups, drop, rays, sse, restore_passes: passes }
}

/// Most verification rounds per pass of [`clean`]: each empties the groups found unneeded,
/// renders the training rays through the result, and brings back the groups whose rays got worse
/// than the tolerance.
pub const VERIFY_ROUNDS: usize = 3;

/// One pass of [`clean`].
#[derive(Clone, Debug)]
pub struct CleanPass {
    /// Groups the training rays reach, and how many were emptied.
    pub weighted: usize,
    pub unneeded: usize,
    pub restore_passes: usize,
    /// Training-ray PSNR before the pass, and as [`assess`] predicted it after.
    pub psnr_before: f64,
    pub psnr_predicted: f64,
    /// Per verification round: the training rays' PSNR through the emptied volume and how many
    /// groups came back.
    pub verified: Vec<(f64, usize)>,
    pub vertices_emptied: usize,
}

/// PSNR (data range 1) of `rays` rays whose squared errors, summed over 3 channels, sum to `sse`.
pub fn rays_psnr(sse: f64, rays: u64) -> f64 {
    -10.0 * (sse / (3.0 * rays.max(1) as f64)).log10()
}

/// Empty what the training photos do not need, in up to `passes` passes (each assesses the volume
/// as the last left it: emptying the skin of an opaque floater exposes its inside), each pass's
/// choice verified for up to [`VERIFY_ROUNDS`] rounds; `empty` is the renderer's empty feature and
/// `occupancy` is rebuilt after each pass. Stops after a pass that empties nothing.
#[allow(clippy::too_many_arguments)]
pub fn clean(volume: &mut Volume, occupancy: &mut Occupancy, weights: &Weights<f32>, empty: &[f32], frames: &[Frame], opts: &NeedOptions, passes: usize) -> Vec<CleanPass> {
    let res = volume.view().res;
    let mut out = vec![];
    for _ in 0..passes.max(1) {
        let mut map = assess(&volume.view(), weights, occupancy, frames, opts);
        let predicted = training_error(&volume.view(), weights, occupancy, frames, opts, Some(&map.drop));
        let mut verified = vec![];
        for _ in 0..VERIFY_ROUNDS {
            let mut cleaned = volume.clone();
            cleaned.empty_unseen(&map.keep_mask(res), empty);
            let occ = super::load::render_occupancy(&cleaned.view(), weights);
            let v = verify(&volume.view(), occupancy, &cleaned.view(), &occ, weights, frames, opts, &map.drop);
            let mut back = 0;
            for (d, (w, loss)) in map.drop.iter_mut().zip(&v.groups) {
                if *d && *loss > opts.tolerance as f64 * w {
                    *d = false;
                    back += 1;
                }
            }
            verified.push((rays_psnr(v.sse, v.rays), back));
            if back == 0 {
                break;
            }
        }
        let (weighted, unneeded) = map.counts();
        let vertices_emptied = volume.empty_unseen(&map.keep_mask(res), empty);
        *occupancy = super::load::render_occupancy(&volume.view(), weights);
        out.push(CleanPass { weighted, unneeded, restore_passes: map.restore_passes, psnr_before: rays_psnr(map.sse, map.rays), psnr_predicted: rays_psnr(predicted.1, predicted.0), verified, vertices_emptied });
        if vertices_emptied == 0 {
            break;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_group_that_changes_nothing_is_unneeded_and_one_that_matters_is_kept() {
        let tol = NeedOptions::default().tolerance;
        assert!(GroupNeed { weight: 10.0, alone: 1e-5, restore: -0.2, rays: 30 }.unneeded(tol));
        assert!(!GroupNeed { weight: 10.0, alone: 1.0, restore: 0.0, rays: 30 }.unneeded(tol), "emptying it alone hurts");
        assert!(!GroupNeed { weight: 10.0, alone: 0.0, restore: 1.0, rays: 30 }.unneeded(tol), "a share of a soft surface");
        assert!(!GroupNeed::default().unneeded(tol), "no weight: left alone");
    }
}
