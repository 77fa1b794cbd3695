//! The step's one interface, [`StepBackend`], and its two implementations: the CPU reference
//! ([`CpuSteps`]) and wgpu ([`WgpuSteps`], where the renderer, the volumes and their optimiser
//! state stay on the device for the whole run and are read back for checkpoints and outputs).
//!
//! The trainer's loop calls these in the same order on either backend, and draws every random
//! seed itself, so both train on the same rays.

use super::adam::{AdamParams, AdamState, RowMoments};
use super::config::{Loss, OptimizerAtStage, TrainConfig};
use super::scene::SceneState;
use super::schedule::Refresh;
use super::step::{train_step, StepStats, TaskWork, TASKS};
use crate::math::colour::COLOUR_PARAMS;
use crate::backend::wgpu::train::GpuTrainer;
use crate::backend::wgpu::GpuContext;
use std::sync::Arc;
use crate::metrics::{score_render, score_view, Scoring};
use crate::render::occupancy::{occupancy_cells, occupancy_points, scale_for_space};
use crate::render::RenderOptions;
use crate::renderer::mlp::Weights;
use crate::renderer::Renderer;
use crate::volume::{DenseVolume, Occupancy, SparseVolume};
use anyhow::{bail, Context};

/// What the trainer asks of a backend. `idx` is the scene's index in the run.
pub trait StepBackend {
    /// Mean PSNR of the scene's evaluation views (NaN without any).
    fn eval_psnr(&self, idx: usize, s: &SceneState, weights: &Weights<f32>, cfg: &TrainConfig) -> anyhow::Result<f64>;
    /// Upsample the scene to `res` for the next stage; `prune` keeps only the bricks near occupied
    /// cells (dilated by that many bricks), the others read `empty`.
    fn upsample(&mut self, idx: usize, s: &mut SceneState, res: usize, cfg: &TrainConfig, prune: Option<usize>, empty: &[f32]) -> anyhow::Result<()>;
    /// Fold the density at jittered cell points into the occupancy grid (`decay` first, then the
    /// running maximum, then `threshold`).
    #[allow(clippy::too_many_arguments)]
    fn refresh_occupancy(&mut self, idx: usize, s: &mut SceneState, weights: &Weights<f32>, decay: f32, threshold: f32, which: Refresh, seed: u64) -> anyhow::Result<()>;
    /// One optimisation step of the scene's volume (and its colour corrections); the renderer's
    /// gradient is kept for [`StepBackend::update_renderer`] unless `frozen`.
    #[allow(clippy::too_many_arguments)]
    fn step(&mut self, idx: usize, s: &mut SceneState, weights: &Weights<f32>, cfg: &TrainConfig, lr_volume: f32, seed: u64, frozen: bool) -> anyhow::Result<StepStats>;
    /// Adam on the renderer from the last step's gradient; `weights` follow. An `Err` of
    /// [`Diverged`] says why the run cannot go on.
    fn update_renderer(&mut self, renderer: &mut Renderer, adam: &mut AdamState, weights: &mut Weights<f32>, lr: f32) -> anyhow::Result<()>;
    /// Bring the host copies up to date (before checkpoints and outputs).
    fn sync_host(&mut self, scenes: &mut [SceneState], renderer: &mut Renderer, adam: &mut AdamState) -> anyhow::Result<()>;
    /// After a checkpoint in mid-run: drop what [`StepBackend::sync_host`] copied, if the device
    /// holds it.
    fn release_host(&mut self, scenes: &mut [SceneState]);
    /// Whether the host volume is the one trained (so absent bricks can be given the current
    /// renderer's empty feature before a refresh).
    fn trains_host_volume(&self) -> bool;
    /// Bring the host renderer's parameters up to date (wgpu trains them on the device; the
    /// moments stay there).
    fn read_renderer(&mut self, renderer: &mut Renderer) -> anyhow::Result<()>;
    /// Set the vertices of scene `idx` that `seen` (dense vertex order) leaves out to `empty` (the
    /// renderer's empty feature), on whichever copy is trained; how many changed.
    fn empty_unseen(&mut self, idx: usize, s: &mut SceneState, seen: &[bool], empty: &[f32]) -> anyhow::Result<usize>;
    /// The end of the run: the host holds everything; anything to report.
    fn finish(&mut self, scenes: &mut [SceneState], renderer: &mut Renderer, adam: &mut AdamState) -> anyhow::Result<()>;
}

/// The run cannot go on: a value left the supported range (the message says which, and what to
/// lower).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Diverged(pub String);

/// The backend a run trains on.
pub fn for_backend(backend: &crate::backend::Backend, cfg: &TrainConfig, scenes: &mut [SceneState], renderer: &Renderer, renderer_adam: &AdamState) -> anyhow::Result<Box<dyn StepBackend>> {
    Ok(match backend {
        crate::backend::Backend::Cpu => Box::new(CpuSteps::new(renderer.params.len())),
        crate::backend::Backend::Wgpu(ctx) => Box::new(WgpuSteps::new(ctx, cfg, scenes, renderer, renderer_adam)?),
    })
}

/// The CPU reference: [`train_step`] on all cores, with its per-task buffers kept between steps.
pub struct CpuSteps {
    works: Vec<TaskWork>,
    hash: super::hash_step::HashWork,
    nerf: super::nerf_step::NerfWork,
    renderer_grad: Vec<f32>,
}

impl CpuSteps {
    pub fn new(renderer_params: usize) -> Self {
        Self { works: (0..TASKS).map(|_| TaskWork::default()).collect(), hash: Default::default(), nerf: Default::default(), renderer_grad: vec![0.0; renderer_params] }
    }
}

fn eval_options(cfg: &TrainConfig) -> RenderOptions {
    RenderOptions { step_per_voxel: cfg.step_per_voxel, ..Default::default() }
}

impl StepBackend for CpuSteps {
    fn eval_psnr(&self, _idx: usize, s: &SceneState, weights: &Weights<f32>, cfg: &TrainConfig) -> anyhow::Result<f64> {
        if s.eval_views.is_empty() {
            return Ok(f64::NAN);
        }
        let scoring = Scoring { blend: cfg.blend, background: s.dataset.background };
        let score = |i: usize| {
            let frame = &s.dataset.test[i];
            let (geometry, res, opts) = (s.volume.view(), s.volume.res, eval_options(cfg));
            let out = match (&s.hash, &s.nerf) {
                (Some(h), _) => crate::render::image::render_field(&frame.camera, weights, &geometry, &h.grid.view(res), &s.occupancy, &opts),
                (_, Some(n)) => crate::render::image::render_field(&frame.camera, weights, &geometry, &n.field.view(res), &s.occupancy, &opts),
                (None, None) => return score_view(frame, weights, &geometry, &s.occupancy, &opts, scoring, false).0.psnr,
            };
            score_render(frame, &out, scoring, false).psnr
        };
        let sum: f64 = s.eval_views.iter().map(|&i| score(i)).sum();
        Ok(sum / s.eval_views.len() as f64)
    }

    fn upsample(&mut self, _idx: usize, s: &mut SceneState, res: usize, cfg: &TrainConfig, prune: Option<usize>, empty: &[f32]) -> anyhow::Result<()> {
        s.upsample(res, cfg.optimizer_at_stage, cfg, prune, empty);
        Ok(())
    }

    fn refresh_occupancy(&mut self, _idx: usize, s: &mut SceneState, weights: &Weights<f32>, decay: f32, threshold: f32, which: Refresh, seed: u64) -> anyhow::Result<()> {
        match which {
            Refresh::All { passes } => s.refresh_occupancy(weights, decay, threshold, passes, seed),
            Refresh::Part { of, index } => s.refresh_occupancy_part(weights, decay, threshold, of, index, seed),
        }
        Ok(())
    }

    fn step(&mut self, _idx: usize, s: &mut SceneState, weights: &Weights<f32>, cfg: &TrainConfig, lr_volume: f32, seed: u64, frozen: bool) -> anyhow::Result<StepStats> {
        Ok(match (&s.hash, &s.nerf) {
            (Some(_), _) => super::hash_step::train_step_hash(s, weights, cfg, lr_volume, seed, &mut self.hash, &mut self.renderer_grad, frozen),
            (_, Some(_)) => super::nerf_step::train_step_nerf(s, weights, cfg, lr_volume, seed, &mut self.nerf, &mut self.renderer_grad, frozen),
            (None, None) => train_step(s, weights, cfg, lr_volume, seed, &mut self.works, &mut self.renderer_grad, frozen),
        })
    }

    fn update_renderer(&mut self, renderer: &mut Renderer, adam: &mut AdamState, weights: &mut Weights<f32>, lr: f32) -> anyhow::Result<()> {
        if let Some((i, g)) = self.renderer_grad.iter().enumerate().find(|(_, g)| !g.is_finite()) {
            return Err(Diverged(format!("renderer gradient {i} is {g} (lower the learning rates)")).into());
        }
        adam.update_dense(&AdamParams::default(), lr, &mut renderer.params, &self.renderer_grad);
        if let Some((i, x)) = crate::math::first_out_of_range(&renderer.params) {
            return Err(Diverged(format!("renderer parameter {i} is {x}, beyond the supported ±{} (lower lr_renderer)", crate::math::VALUE_ABS_MAX)).into());
        }
        *weights = Weights::new(renderer);
        Ok(())
    }

    fn sync_host(&mut self, _: &mut [SceneState], _: &mut Renderer, _: &mut AdamState) -> anyhow::Result<()> {
        Ok(())
    }

    fn release_host(&mut self, _: &mut [SceneState]) {}

    fn trains_host_volume(&self) -> bool {
        true
    }

    fn read_renderer(&mut self, _: &mut Renderer) -> anyhow::Result<()> {
        Ok(())
    }

    fn empty_unseen(&mut self, _idx: usize, s: &mut SceneState, seen: &[bool], empty: &[f32]) -> anyhow::Result<usize> {
        Ok(s.volume.empty_unseen(seen, empty))
    }

    fn finish(&mut self, _: &mut [SceneState], _: &mut Renderer, _: &mut AdamState) -> anyhow::Result<()> {
        Ok(())
    }
}

/// wgpu: the device trains the dense layout; the host keeps each scene's geometry (resolution,
/// box, space), its occupancy and Adam's step count.
pub struct WgpuSteps {
    g: GpuTrainer,
}

impl WgpuSteps {
    /// Upload the run (a resumed sparse volume is densified); refuses what the device cannot train.
    pub fn new(ctx: &Arc<GpuContext>, cfg: &TrainConfig, scenes: &mut [SceneState], renderer: &Renderer, renderer_adam: &AdamState) -> anyhow::Result<Self> {
        if cfg.tv_weight > 0.0 {
            bail!("tv_weight > 0 is not supported on the wgpu backend yet (use --backend cpu)");
        }
        if cfg.shell_opacity_cameras > 0 && scenes.iter().any(|s| s.volume.space.contraction(s.volume.scene_box).is_some()) {
            eprintln!("note: shell_opacity_cameras (the shell penalty weighted by coverage) is CPU-only: the wgpu trainer applies the shell penalty without it (set shell_opacity_cameras: 0 to match it on the CPU)");
        }
        if cfg.encoding.nerf_spec().is_some() {
            bail!("the NeRF baseline (encoding: Nerf) trains on the CPU only: not on wgpu (use --backend cpu)");
        }
        if cfg.encoding.hash_spec().is_some() {
            bail!("hash-grid scenes (encoding: Hash) train on the CPU only for now: not on wgpu yet (use --backend cpu)");
        }
        let dense: Vec<_> = scenes
            .iter()
            .map(|s| {
                let (m, v) = s.adam.split();
                (s.volume.to_dense(), s.volume.rows_to_dense(&m), s.volume.rows_to_dense(&v))
            })
            .collect();
        let list: Vec<_> = scenes.iter().zip(&dense).map(|(s, (v, m, vv))| (v, &m[..], &vv[..], &s.occupancy)).collect();
        let mut g = GpuTrainer::new(ctx.clone(), renderer, &renderer_adam.m, &renderer_adam.v, &list).context("uploading the run to the device")?;
        g.shell_opacity = cfg.shell_opacity;
        g.distortion = cfg.distortion;
        g.shell_sky_power = cfg.shell_opacity_sky_power;
        g.shell_sky_floor = cfg.shell_opacity_sky_floor;
        g.distortion_sky = cfg.distortion_sky;
        scenes.iter_mut().for_each(release_scene);
        Ok(Self { g })
    }
}

/// The host copies of what lives on the device are dropped (metadata stays).
fn release_scene(s: &mut SceneState) {
    s.volume = SparseVolume::empty(s.volume.res, s.volume.channels, s.volume.scene_box, s.volume.space, &vec![0.0; s.volume.channels]);
    s.adam = RowMoments::default();
    s.touched = Vec::new();
}

impl StepBackend for WgpuSteps {
    fn eval_psnr(&self, idx: usize, s: &SceneState, _: &Weights<f32>, cfg: &TrainConfig) -> anyhow::Result<f64> {
        if s.eval_views.is_empty() {
            return Ok(f64::NAN);
        }
        let scoring = Scoring { blend: cfg.blend, background: s.dataset.background };
        let mut sum = 0.0;
        for &i in &s.eval_views {
            let f = &s.dataset.test[i];
            sum += score_render(f, &self.g.render(idx, &f.camera, &eval_options(cfg))?, scoring, false).psnr;
        }
        Ok(sum / s.eval_views.len() as f64)
    }

    fn upsample(&mut self, idx: usize, s: &mut SceneState, res: usize, cfg: &TrainConfig, _prune: Option<usize>, empty: &[f32]) -> anyhow::Result<()> {
        s.volume = SparseVolume::empty(res, s.volume.channels, s.volume.scene_box, s.volume.space, empty);
        s.occupancy = Occupancy::full(occupancy_cells(res, cfg.occupancy_cells_max), s.volume.scene_box);
        let carry = cfg.optimizer_at_stage == OptimizerAtStage::Carry;
        if !carry {
            s.adam.step = 0;
        }
        Ok(self.g.upsample(idx, res, carry, &s.occupancy)?)
    }

    /// The CPU's jittered points, densities from the device, the CPU's running-maximum update, the
    /// result uploaded.
    fn refresh_occupancy(&mut self, idx: usize, s: &mut SceneState, _: &Weights<f32>, decay: f32, threshold: f32, which: Refresh, seed: u64) -> anyhow::Result<()> {
        let (passes, stride, phase) = match which {
            Refresh::All { passes } => (passes, 1, 0),
            Refresh::Part { of, index } => (1, of, index % of),
        };
        for pass in 0..passes {
            let pts = occupancy_points(&s.occupancy, &s.volume.view(), pass, stride, phase, seed);
            let sigma = scale_for_space(self.g.density_at(idx, &pts)?, &s.occupancy, &s.volume.view(), stride, phase);
            s.occupancy.update_strided(&sigma, stride, phase, if pass == 0 { decay } else { 1.0 }, threshold);
        }
        self.g.set_occupancy(idx, &s.occupancy);
        Ok(())
    }

    /// A step on the rays the CPU step would draw.
    fn step(&mut self, idx: usize, s: &mut SceneState, _: &Weights<f32>, cfg: &TrainConfig, lr_volume: f32, seed: u64, frozen: bool) -> anyhow::Result<StepStats> {
        let drawn = super::step::draw_rays(s, cfg, seed);
        let rays: Vec<_> = drawn.iter().map(|d| crate::backend::wgpu::render::gpu_ray(&d.ray, d.jitter, d.bg)).collect();
        // w: the pixel's alpha, the opacity term's target (`TrainBackground::Expected`)
        let targets: Vec<[f32; 4]> = drawn.iter().map(|d| [d.target[0], d.target[1], d.target[2], d.alpha]).collect();
        self.g.opacity_weight = super::step::backgrounds(s, cfg).2;
        let loss_kind = match cfg.loss {
            Loss::Mse => 0,
            Loss::Huber => 1,
        };
        // each ray's image correction, when the run learns them
        let colour: Option<Vec<_>> = s.colour.as_ref().filter(|_| cfg.colour_correction.is_some()).map(|c| drawn.iter().map(|d| c.params[d.frame]).collect());
        let out = self.g.forward_backward_corrected(idx, &rays, &targets, colour.as_deref(), loss_kind, cfg.blend, cfg.step_at(s.volume.res), 4096, frozen)?;
        s.adam.step += 1;
        self.g.adam_volume(idx, lr_volume, s.adam.step);
        let n = rays.len();
        if colour.is_some() {
            // per frame, in ray order, scaled per ray like the loss; the host's update, as the CPU's
            let mut g = vec![0.0f32; s.dataset.train.len() * COLOUR_PARAMS];
            let scale = 1.0 / n as f32;
            for (d, rg) in drawn.iter().zip(&out.colour_grad) {
                for k in 0..COLOUR_PARAMS {
                    g[d.frame * COLOUR_PARAMS + k] += rg[k] * scale;
                }
            }
            super::step::update_colour_corrections(s, cfg, lr_volume, g);
        }
        let (mut loss, mut mse) = (0.0f64, 0.0f64);
        for r in 0..n {
            loss += out.ray_out[2 * r + 1][0] as f64;
            mse += out.ray_out[2 * r + 1][1] as f64;
        }
        Ok(StepStats { loss: loss / n as f64, mse: mse / n as f64, rays: n, live_samples: out.samples, marched_samples: out.samples, volume_out_of_range: false, touched_rows: 0, phases: Default::default() })
    }

    /// The parameters stay on the device; they are range-checked when read back (every checkpoint
    /// and the end).
    fn update_renderer(&mut self, _: &mut Renderer, adam: &mut AdamState, _: &mut Weights<f32>, lr: f32) -> anyhow::Result<()> {
        adam.step += 1;
        self.g.adam_renderer(lr, adam.step);
        Ok(())
    }

    fn sync_host(&mut self, scenes: &mut [SceneState], renderer: &mut Renderer, renderer_adam: &mut AdamState) -> anyhow::Result<()> {
        let (p, m, v) = self.g.read_renderer()?;
        renderer.params = p;
        renderer_adam.m = m;
        renderer_adam.v = v;
        for (i, s) in scenes.iter_mut().enumerate() {
            // the device trains the dense layout: every brick kept
            let (d, m, v) = self.g.read_scene(i)?;
            let (res, ch, b) = (s.volume.res, s.volume.channels, s.volume.scene_box);
            s.volume = SparseVolume::full(&DenseVolume { res, channels: ch, scene_box: b, space: s.volume.space, data: d, frames: None }, &vec![0.0; ch]);
            s.adam = RowMoments::from_split(&s.volume.dense_to_rows(&m), &s.volume.dense_to_rows(&v), s.adam.step);
        }
        Ok(())
    }

    fn release_host(&mut self, scenes: &mut [SceneState]) {
        scenes.iter_mut().for_each(release_scene);
    }

    fn trains_host_volume(&self) -> bool {
        false
    }

    fn read_renderer(&mut self, renderer: &mut Renderer) -> anyhow::Result<()> {
        renderer.params = self.g.read_renderer()?.0;
        Ok(())
    }

    /// The device's dense volume read back, emptied and written again.
    fn empty_unseen(&mut self, idx: usize, s: &mut SceneState, seen: &[bool], empty: &[f32]) -> anyhow::Result<usize> {
        let (mut d, _, _) = self.g.read_scene(idx)?;
        let n = crate::volume::coverage::empty_unseen_dense(&mut d, s.volume.res, seen, empty);
        if n > 0 {
            self.g.write_volume(idx, &d);
        }
        Ok(n)
    }

    fn finish(&mut self, scenes: &mut [SceneState], renderer: &mut Renderer, adam: &mut AdamState) -> anyhow::Result<()> {
        self.sync_host(scenes, renderer, adam)?;
        if let Some(r) = self.g.ctx.profile_report() {
            eprint!("{r}");
        }
        Ok(())
    }
}
