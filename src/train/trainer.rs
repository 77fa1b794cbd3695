//! The training loop: coarse-to-fine stages under a step or wall-clock budget, several scenes with
//! one shared renderer (rounds of `steps_per_round` on one drawn scene), or one new volume against a
//! frozen renderer. Logs error against run time (evaluation excluded from the clock), checkpoints,
//! and writes the renderer, one volume per scene, `log.csv`, `psnr_vs_time.png` and `summary.json`.

use super::adam::{AdamParams, AdamState};
use super::checkpoint::{self, CheckpointState};
use super::config::{TrainConfig, Until};
use super::scene::{occupancy_cells, occupancy_threshold, SceneState};
use super::step::{train_step, StepPhases, StepStats, TaskWork, TASKS};
use crate::backend::wgpu::train::GpuTrainer;
use crate::backend::Backend;
use crate::dataset::Dataset;
use crate::metrics::{plot_psnr_vs_time, score_render, score_view, LogRow, RunLog, Scoring};
use crate::render::RenderOptions;
use crate::renderer::mlp::Weights;
use crate::renderer::{save_renderer, Renderer, RendererSpec};
use crate::volume::{DenseVolume, SparseVolume, VolumeMeta};
use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How much training a run gets.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum Budget {
    Seconds(f64),
    Steps(u64),
}

/// Where the renderer comes from.
#[derive(Clone, Debug)]
pub enum RendererSource {
    /// A new renderer, trained with the volumes.
    New,
    /// A trained renderer (and the file it came from), frozen: only the volumes are optimised.
    Frozen(Renderer, PathBuf),
}

pub struct TrainJob {
    /// (scene name, dataset).
    pub scenes: Vec<(String, Dataset)>,
    pub config: TrainConfig,
    pub budget: Budget,
    pub renderer: RendererSource,
    pub out: PathBuf,
    pub resume: bool,
    pub progress: bool,
}

#[derive(Clone, Debug, Serialize)]
pub struct SceneSummary {
    pub name: String,
    pub dataset: String,
    pub volume_file: String,
    pub final_test_psnr: f64,
    pub resolution: usize,
    pub occupied_fraction: f32,
    /// How the volume file stores its features (sparse: the fraction of bricks kept).
    pub storage: crate::volume::VolumeStorage,
    /// Fraction of the bricks the training held at the end (1: dense training).
    pub trained_bricks_kept: f64,
    /// Bytes the training held for this volume at the end: features, Adam's two moments, the
    /// per-row gradient slots and the brick index.
    pub training_bytes: usize,
}

/// Where one coarse-to-fine stage's training time went (this run's part of it, on resume).
#[derive(Clone, Debug, Default, Serialize)]
pub struct StageSummary {
    pub resolution: usize,
    pub steps: u64,
    /// Training-clock seconds in the stage (evaluation excluded).
    pub seconds: f64,
    pub live_samples: u64,
    pub marched_samples: u64,
    /// Volume rows (vertices) updated by Adam, summed over the stage's steps.
    pub touched_rows: u64,
    /// Live samples per training second of the stage.
    pub samples_per_second: f64,
    /// Seconds in the phases of the steps (CPU backend; zero on wgpu).
    pub step_phases: StepPhases,
    /// Seconds refreshing the occupancy grid and the empty feature.
    pub occupancy_seconds: f64,
    /// Seconds in the renderer's Adam update and weight unpacking.
    pub renderer_update_seconds: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct TrainSummary {
    pub budget: Budget,
    /// How straight alpha was blended onto the background, for the targets and every PSNR.
    pub blend: crate::math::blend::AlphaBlend,
    pub steps: u64,
    pub train_seconds: f64,
    pub eval_seconds: f64,
    pub rays: u64,
    pub live_samples: u64,
    pub marched_samples: u64,
    /// Live samples (full forward + backward) per training second.
    pub samples_per_second: f64,
    pub frozen_renderer: bool,
    /// The renderer the volumes belong to (this run's, or the frozen one it was fitted against).
    pub renderer_file: String,
    pub renderer_id: String,
    pub scenes: Vec<SceneSummary>,
    /// Per stage reached in this run, in order.
    pub stages: Vec<StageSummary>,
    pub log: Vec<LogRow>,
    /// Training MSE (display space) of every step, in order (in memory only: the loss-curve
    /// comparison between backends reads it).
    #[serde(skip)]
    pub step_mse: Vec<f64>,
}

/// Whether stage `stage` is over. `Steps` / `Seconds` count from the stage's start; `Share` stages
/// end at their cumulative share of the budget from the start of the run (so a resumed run with a
/// new budget keeps a consistent schedule). The last stage runs until the budget is spent.
fn stage_over(cfg: &TrainConfig, stage: usize, budget: Budget, step: u64, secs: f64, steps_in: u64, secs_in: f64) -> bool {
    let total_share: f64 = cfg.stages.iter().map(|s| if let Until::Share(f) = s.until { f } else { 0.0 }).sum();
    let cum_share: f64 = cfg.stages[..=stage].iter().map(|s| if let Until::Share(f) = s.until { f } else { 0.0 }).sum();
    match cfg.stages[stage].until {
        Until::Steps(n) => steps_in >= n,
        Until::Seconds(s) => secs_in >= s,
        Until::Share(_) if stage + 1 == cfg.stages.len() => false,
        Until::Share(_) => match budget {
            Budget::Seconds(b) => secs >= b * cum_share / total_share,
            Budget::Steps(b) => step as f64 >= b as f64 * cum_share / total_share,
        },
    }
}

fn progress(budget: Budget, step: u64, secs: f64) -> f64 {
    match budget {
        Budget::Seconds(b) => secs / b,
        Budget::Steps(b) => step as f64 / b as f64,
    }
}

/// Render the evaluation views of a scene; mean PSNR.
fn eval_scene(s: &SceneState, weights: &Weights<f32>, cfg: &TrainConfig) -> f64 {
    if s.eval_views.is_empty() {
        return f64::NAN;
    }
    let opts = RenderOptions { step_per_voxel: cfg.step_per_voxel, ..Default::default() };
    let scoring = Scoring { blend: cfg.blend, background: s.dataset.background };
    let sum: f64 = s.eval_views.iter().map(|&i| score_view(&s.dataset.test[i], weights, &s.volume.view(), &s.occupancy, &opts, scoring, false).0.psnr).sum();
    sum / s.eval_views.len() as f64
}

/// Mean PSNR of a scene's evaluation views rendered on the device.
fn eval_scene_gpu(g: &GpuTrainer, idx: usize, s: &SceneState, cfg: &TrainConfig) -> anyhow::Result<f64> {
    if s.eval_views.is_empty() {
        return Ok(f64::NAN);
    }
    let opts = RenderOptions { step_per_voxel: cfg.step_per_voxel, ..Default::default() };
    let scoring = Scoring { blend: cfg.blend, background: s.dataset.background };
    let mut sum = 0.0;
    for &i in &s.eval_views {
        let f = &s.dataset.test[i];
        let out = g.render(idx, &f.camera, &opts)?;
        sum += score_render(f, &out, scoring, false).psnr;
    }
    Ok(sum / s.eval_views.len() as f64)
}

/// One train image's learnt colour correction, as `OUT/colour/<scene>.json` lists them:
/// `correct(p) = linear_to_srgb(matrix lin(p) + bias)` ([`crate::math::colour`]).
#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ColourCorrectionEntry {
    pub file: String,
    pub matrix: [[f32; 3]; 3],
    pub bias: [f32; 3],
}

fn write_colour_corrections(path: &std::path::Path, ds: &crate::dataset::Dataset, c: &super::scene::ColourState) -> anyhow::Result<()> {
    let list: Vec<ColourCorrectionEntry> = ds.train.iter().zip(&c.params).map(|(f, p)| ColourCorrectionEntry { file: f.file.display().to_string(), matrix: [[p[0], p[1], p[2]], [p[3], p[4], p[5]], [p[6], p[7], p[8]]], bias: [p[9], p[10], p[11]] }).collect();
    crate::io::atomic::create_dir_all_for(path)?;
    crate::io::atomic_write(path, serde_json::to_string_pretty(&list)?.as_bytes()).with_context(|| format!("writing {}", path.display()))
}

/// The host copies of what lives on the device during a wgpu run are dropped (metadata stays).
fn release_host(s: &mut SceneState) {
    s.volume = SparseVolume::empty(s.volume.res, s.volume.channels, s.volume.scene_box, s.volume.space, &vec![0.0; s.volume.channels]);
    s.adam.m = Vec::new();
    s.adam.v = Vec::new();
    s.touched = Vec::new();
}

/// Read the device state back into the host structures (before checkpoints and outputs).
fn sync_host(g: &GpuTrainer, scenes: &mut [SceneState], renderer: &mut Renderer, renderer_adam: &mut AdamState) -> anyhow::Result<()> {
    let (p, m, v) = g.read_renderer()?;
    renderer.params = p;
    renderer_adam.m = m;
    renderer_adam.v = v;
    for (i, s) in scenes.iter_mut().enumerate() {
        // the device trains the dense layout: every brick kept
        let (d, m, v) = g.read_scene(i)?;
        let (res, ch, b) = (s.volume.res, s.volume.channels, s.volume.scene_box);
        s.volume = SparseVolume::full(&DenseVolume { res, channels: ch, scene_box: b, space: s.volume.space, data: d }, &vec![0.0; ch]);
        s.adam.m = s.volume.dense_to_rows(&m);
        s.adam.v = s.volume.dense_to_rows(&v);
    }
    Ok(())
}

/// Occupancy refresh on the device: the CPU's jittered points, densities from the device, the
/// CPU's running-maximum update, the result uploaded.
#[allow(clippy::too_many_arguments)]
fn refresh_gpu(g: &mut GpuTrainer, idx: usize, s: &mut SceneState, decay: f32, threshold: f32, passes: usize, stride: usize, phase: usize, seed: u64) -> anyhow::Result<()> {
    for pass in 0..passes {
        let pts = super::scene::occupancy_points(&s.occupancy, &s.volume.view(), pass, stride, phase, seed);
        let sigma = g.density_at(idx, &pts)?;
        s.occupancy.update_strided(&sigma, stride, phase, if pass == 0 { decay } else { 1.0 }, threshold);
    }
    g.set_occupancy(idx, &s.occupancy);
    Ok(())
}

/// One training step on the device, on the rays the CPU step would draw.
fn gpu_step(g: &mut GpuTrainer, idx: usize, s: &mut SceneState, cfg: &TrainConfig, lr_volume: f32, seed: u64, frozen: bool) -> anyhow::Result<StepStats> {
    let drawn = super::step::draw_rays(s, cfg, seed);
    let rays: Vec<_> = drawn.iter().map(|d| crate::backend::wgpu::render::gpu_ray(&d.ray, d.jitter, d.bg)).collect();
    let targets: Vec<[f32; 4]> = drawn.iter().map(|d| [d.target[0], d.target[1], d.target[2], 0.0]).collect();
    let loss_kind = match cfg.loss {
        super::config::Loss::Mse => 0,
        super::config::Loss::Huber => 1,
    };
    let out = g.forward_backward(idx, &rays, &targets, loss_kind, cfg.blend, cfg.step_per_voxel, 4096, frozen)?;
    s.adam.step += 1;
    g.adam_volume(idx, lr_volume, s.adam.step);
    let n = rays.len();
    let (mut loss, mut mse) = (0.0f64, 0.0f64);
    for r in 0..n {
        loss += out.ray_out[2 * r + 1][0] as f64;
        mse += out.ray_out[2 * r + 1][1] as f64;
    }
    Ok(StepStats { loss: loss / n as f64, mse: mse / n as f64, rays: n, live_samples: out.samples, marched_samples: out.samples, volume_out_of_range: false, touched_rows: 0, phases: Default::default() })
}

/// [`train_on`] the CPU backend.
pub fn train(job: TrainJob) -> anyhow::Result<TrainSummary> {
    train_on(job, &Backend::Cpu)
}

/// Train on a backend. On wgpu the renderer, the volumes and their optimiser state stay on the
/// device for the whole run; they are read back for checkpoints and the outputs.
pub fn train_on(job: TrainJob, backend: &Backend) -> anyhow::Result<TrainSummary> {
    let cfg = &job.config;
    cfg.validate().map_err(|e| anyhow::anyhow!("training config: {e}"))?;
    if job.scenes.is_empty() {
        bail!("no datasets given");
    }
    let frozen = matches!(job.renderer, RendererSource::Frozen(..));
    let mut renderer = match &job.renderer {
        RendererSource::New => Renderer::<f32>::init(RendererSpec { view_dependent: cfg.view_dependent }, cfg.seed),
        RendererSource::Frozen(r, _) => r.clone(),
    };
    let res0 = cfg.stages[0].resolution;
    let mut scenes: Vec<SceneState> = job
        .scenes
        .into_iter()
        .enumerate()
        .map(|(i, (name, ds))| {
            let space = cfg.space.resolve(ds.has_alpha);
            let mut v = DenseVolume::random(res0, crate::renderer::FEATURES, space.grid_box(ds.scene_box), cfg.init_scale, cfg.seed.wrapping_add(1 + i as u64));
            v.space = space;
            SceneState::new(name, ds, SparseVolume::full(&v, &[0.0; crate::renderer::FEATURES]), cfg)
        })
        .collect();
    std::fs::create_dir_all(&job.out).with_context(|| format!("creating {}", job.out.display()))?;
    let ck_dir = job.out.join("checkpoint");
    let mut renderer_adam = AdamState::new(renderer.params.len());
    let mut st = CheckpointState { step: 0, seconds: 0.0, stage: 0, stage_start_step: 0, stage_start_seconds: 0.0, renderer_adam_step: 0, scenes: scenes.iter().map(|s| s.name.clone()).collect(), dir: None };
    if job.resume {
        let (s, r, a) = checkpoint::load(&ck_dir, &mut scenes).with_context(|| format!("resuming from {}", ck_dir.display()))?;
        if frozen && r.id != renderer.id {
            bail!("checkpoint renderer {} differs from the frozen renderer {}", r.id, renderer.id);
        }
        renderer = r;
        renderer_adam = a;
        st = s;
        for sc in scenes.iter_mut() {
            sc.occupancy = crate::volume::Occupancy::full(occupancy_cells(sc.volume.res, cfg.occupancy_cells_max), sc.volume.scene_box);
        }
        eprintln!("resumed from {} at step {} ({:.1} s)", ck_dir.display(), st.step, st.seconds);
    }
    let mut gpu = match backend {
        Backend::Cpu => None,
        Backend::Wgpu(ctx) => {
            if cfg.tv_weight > 0.0 {
                bail!("tv_weight > 0 is not supported on the wgpu backend yet (use --backend cpu)");
            }
            if cfg.colour_correction.is_some() {
                bail!("per-image colour correction trains on the CPU only for now (use --backend cpu)");
            }
            if let Some(s) = scenes.iter().find(|s| s.volume.space != crate::volume::VolumeSpace::Box) {
                bail!("scene {}: contracted volumes (an unbounded scene, --space contract) train on the CPU only for now (use --backend cpu, or --space box)", s.name);
            }
            // the device trains the dense layout (a resumed sparse volume is densified)
            let dense: Vec<_> = scenes.iter().map(|s| (s.volume.to_dense(), s.volume.rows_to_dense(&s.adam.m), s.volume.rows_to_dense(&s.adam.v))).collect();
            let list: Vec<_> = scenes.iter().zip(&dense).map(|(s, (v, m, vv))| (v, &m[..], &vv[..], &s.occupancy)).collect();
            let g = GpuTrainer::new(ctx.clone(), &renderer, &renderer_adam.m, &renderer_adam.v, &list).context("uploading the run to the device")?;
            scenes.iter_mut().for_each(release_host);
            Some(g)
        }
    };
    let mut step_mse = Vec::new();
    let hp = AdamParams::default();
    let mut works: Vec<TaskWork> = (0..TASKS).map(|_| TaskWork::default()).collect();
    let mut rgrad = vec![0.0f32; renderer.params.len()];
    let mut weights = Weights::new(&renderer);
    let mut log = RunLog::default();
    if job.resume {
        // continue the curve: the rows logged up to the checkpoint
        if let Some(rows) = RunLog::read_csv(&job.out.join("log.csv")) {
            log.rows = rows.into_iter().filter(|r| r.step <= st.step).collect();
        }
    }
    let mut rng = rand_pcg::Pcg64::seed_from_u64(cfg.seed ^ 0xc0ffee ^ st.step);
    let mut eval_marks: Vec<f64> = cfg.eval_at_seconds.clone();
    eval_marks.retain(|&t| t > st.seconds);
    let mut next_eval = (st.seconds / cfg.eval_every_seconds).floor() * cfg.eval_every_seconds + cfg.eval_every_seconds;
    let mut next_ck = st.seconds + cfg.checkpoint_every_seconds;
    let (mut loss_acc, mut loss_n) = (0.0f64, 0u64);
    let (mut rays, mut live, mut marched) = (0u64, 0u64, 0u64);
    let mut current = 0usize;
    let mut round_left = 0u64;
    let bar = if job.progress {
        let b = ProgressBar::new(1000);
        b.set_style(ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {msg}").expect("template").progress_chars("=> "));
        b
    } else {
        ProgressBar::hidden()
    };
    let mut last_psnr = f64::NAN;
    let clock_base = st.seconds;
    let clock = Instant::now();
    let mut paused = 0.0f64;
    let mut secs;
    let mut step = st.step;
    let mut stages: Vec<StageSummary> = vec![StageSummary { resolution: cfg.stages[st.stage].resolution, ..Default::default() }];
    let mut stage_clock = clock_base;
    loop {
        secs = clock_base + clock.elapsed().as_secs_f64() - paused;
        if let Some(cur) = stages.last_mut() {
            cur.seconds = secs - stage_clock;
        }
        // evaluation and checkpoints (clock paused)
        let budget_done = match job.budget {
            Budget::Seconds(b) => secs >= b,
            Budget::Steps(b) => step >= b,
        };
        let eval_due = secs >= next_eval || eval_marks.first().is_some_and(|&t| secs >= t) || budget_done;
        if eval_due && step > 0 {
            let t0 = Instant::now();
            for (idx, s) in scenes.iter().enumerate() {
                let p = match &gpu {
                    None => eval_scene(s, &weights, cfg),
                    Some(g) => eval_scene_gpu(g, idx, s, cfg)?,
                };
                last_psnr = p;
                log.rows.push(LogRow { seconds: secs, step, resolution: s.volume.res, train_loss: if loss_n > 0 { loss_acc / loss_n as f64 } else { f64::NAN }, test_psnr: p, scene: s.name.clone() });
                let line = format!("{:8.1} s  step {:6}  {:4}^3  loss {:.5}  test PSNR {:6.2} dB  [{}]", secs, step, s.volume.res, loss_acc / loss_n.max(1) as f64, p, s.name);
                if bar.is_hidden() {
                    eprintln!("{line}");
                } else {
                    bar.println(line);
                }
            }
            // keep the log on disk as it grows, so an interrupted run keeps its curve
            log.write_csv(&job.out.join("log.csv")).with_context(|| format!("writing {}", job.out.join("log.csv").display()))?;
            loss_acc = 0.0;
            loss_n = 0;
            while next_eval <= secs {
                next_eval += cfg.eval_every_seconds;
            }
            eval_marks.retain(|&t| t > secs);
            let dt = t0.elapsed().as_secs_f64();
            paused += dt;
            log.eval_seconds += dt;
        }
        if (cfg.checkpoint_every_seconds > 0.0 && secs >= next_ck) || budget_done {
            let t0 = Instant::now();
            st.step = step;
            st.seconds = secs;
            st.renderer_adam_step = renderer_adam.step;
            if let Some(g) = &gpu {
                sync_host(g, &mut scenes, &mut renderer, &mut renderer_adam)?;
            }
            check_state(step, &renderer, &renderer_adam, &scenes, &ck_dir)?;
            checkpoint::save(&ck_dir, &st, &renderer, &renderer_adam, &scenes)?;
            if gpu.is_some() && !budget_done {
                scenes.iter_mut().for_each(release_host);
            }
            next_ck = secs + cfg.checkpoint_every_seconds;
            paused += t0.elapsed().as_secs_f64();
        }
        if budget_done {
            break;
        }
        // stage transitions
        if stage_over(cfg, st.stage, job.budget, step, secs, step - st.stage_start_step, secs - st.stage_start_seconds) {
            if st.stage + 1 >= cfg.stages.len() {
                break;
            }
            st.stage += 1;
            st.stage_start_step = step;
            st.stage_start_seconds = secs;
            let res = cfg.stages[st.stage].resolution;
            stages.push(StageSummary { resolution: res, ..Default::default() });
            stage_clock = secs;
            // sparse from this stage on (before the occupancy warm-up every cell is occupied, and
            // every brick is kept)
            let prune = cfg.sparse.filter(|sp| res >= sp.from_resolution).map(|sp| sp.dilation);
            let empty = crate::renderer::empty::empty_feature(&renderer).feature;
            for (idx, s) in scenes.iter_mut().enumerate() {
                match &mut gpu {
                    None => s.upsample(res, cfg.optimizer_at_stage, cfg, prune, &empty),
                    Some(g) => {
                        // the device trains the dense layout; the host keeps only the geometry
                        s.volume = SparseVolume::empty(res, s.volume.channels, s.volume.scene_box, s.volume.space, &empty);
                        s.occupancy = crate::volume::Occupancy::full(occupancy_cells(res, cfg.occupancy_cells_max), s.volume.scene_box);
                        let carry = cfg.optimizer_at_stage == super::config::OptimizerAtStage::Carry;
                        if !carry {
                            s.adam.step = 0;
                        }
                        g.upsample(idx, res, carry, &s.occupancy)?;
                    }
                }
                if step >= cfg.occupancy_warmup {
                    let dt = cfg.step_per_voxel * s.volume.voxel_size();
                    let (thr, seed) = (occupancy_threshold(cfg.occupancy_alpha, dt), rng.random());
                    match &mut gpu {
                        None => s.refresh_occupancy(&weights, 0.0, thr, 2, seed),
                        Some(g) => refresh_gpu(g, idx, s, 0.0, thr, 2, 1, 0, seed)?,
                    }
                }
            }
            continue;
        }
        // draw a scene for this round
        if round_left == 0 {
            current = if scenes.len() > 1 { rng.random_range(0..scenes.len()) } else { 0 };
            round_left = cfg.steps_per_round;
        }
        round_left -= 1;
        let s = &mut scenes[current];
        let t_occ = Instant::now();
        if step >= cfg.occupancy_warmup && (step - cfg.occupancy_warmup) % cfg.occupancy_every == 0 {
            if !frozen && gpu.is_none() && s.volume.brick_count() < s.volume.index.len() {
                // absent bricks read the empty feature of the renderer as it is now
                s.volume.set_empty_feature(&crate::renderer::empty::empty_feature(&renderer).feature);
            }
            let dt = cfg.step_per_voxel * s.volume.voxel_size();
            let refresh = (step - cfg.occupancy_warmup) / cfg.occupancy_every;
            let thr = occupancy_threshold(cfg.occupancy_alpha, dt);
            match &mut gpu {
                None if refresh == 0 => s.refresh_occupancy(&weights, cfg.occupancy_decay, thr, 1, rng.random()),
                // a quarter of the cells per refresh (interleaved), so each cell every 4 refreshes
                None => s.refresh_occupancy_part(&weights, cfg.occupancy_decay, thr, 4, refresh as usize, rng.random()),
                Some(g) if refresh == 0 => refresh_gpu(g, current, s, cfg.occupancy_decay, thr, 1, 1, 0, rng.random())?,
                Some(g) => refresh_gpu(g, current, s, cfg.occupancy_decay, thr, 1, 4, refresh as usize % 4, rng.random())?,
            }
        }
        let occ_seconds = t_occ.elapsed().as_secs_f64();
        let decay = cfg.lr_final_factor.powf(progress(job.budget, step, secs).clamp(0.0, 1.0) as f32);
        let stats = match &mut gpu {
            None => train_step(s, &weights, cfg, cfg.lr_volume * decay, rng.random(), &mut works, &mut rgrad, frozen),
            Some(g) => gpu_step(g, current, s, cfg, cfg.lr_volume * decay, rng.random(), frozen)?,
        };
        step_mse.push(stats.mse);
        if !stats.loss.is_finite() {
            bail!("training diverged at step {step}: loss is {} (lower the learning rates); {}", stats.loss, kept(&ck_dir));
        }
        if stats.volume_out_of_range {
            bail!(
                "training diverged at step {step}: volume `{}` has values beyond the supported ±{} (lower lr_volume); {}",
                s.name,
                crate::math::VALUE_ABS_MAX,
                kept(&ck_dir)
            );
        }
        let t_update = Instant::now();
        if !frozen {
            match &gpu {
                None => {
                    if let Some((i, g)) = rgrad.iter().enumerate().find(|(_, g)| !g.is_finite()) {
                        bail!("training diverged at step {step}: renderer gradient {i} is {g} (lower the learning rates); {}", kept(&ck_dir));
                    }
                    renderer_adam.update_dense(&hp, cfg.lr_renderer * decay, &mut renderer.params, &rgrad);
                    if let Some((i, x)) = crate::math::first_out_of_range(&renderer.params) {
                        bail!(
                            "training diverged at step {step}: renderer parameter {i} is {x}, beyond the supported ±{} (lower lr_renderer); {}",
                            crate::math::VALUE_ABS_MAX,
                            kept(&ck_dir)
                        );
                    }
                    weights = Weights::new(&renderer);
                }
                Some(g) => {
                    // device run: parameters stay on the device; they are range-checked when read
                    // back (every checkpoint and the end)
                    renderer_adam.step += 1;
                    g.adam_renderer(cfg.lr_renderer * decay, renderer_adam.step);
                }
            }
        }
        if let Some(cur) = stages.last_mut() {
            cur.steps += 1;
            cur.live_samples += stats.live_samples as u64;
            cur.marched_samples += stats.marched_samples as u64;
            cur.touched_rows += stats.touched_rows as u64;
            cur.step_phases += stats.phases;
            cur.occupancy_seconds += occ_seconds;
            cur.renderer_update_seconds += t_update.elapsed().as_secs_f64();
        }
        step += 1;
        loss_acc += stats.mse;
        loss_n += 1;
        rays += stats.rays as u64;
        live += stats.live_samples as u64;
        marched += stats.marched_samples as u64;
        if step % 8 == 0 {
            let train_s = (secs - st.seconds.min(secs)).max(1e-9);
            bar.set_position((progress(job.budget, step, secs) * 1000.0) as u64);
            bar.set_message(format!(
                "{}^3 loss {:.5} PSNR {:.2} | {:.1} steps/s {:.2} M samples/s",
                s.volume.res,
                stats.mse,
                last_psnr,
                (step - st.step) as f64 / train_s,
                live as f64 / train_s / 1e6
            ));
        }
    }
    bar.finish_and_clear();
    if let Some(g) = &gpu {
        sync_host(g, &mut scenes, &mut renderer, &mut renderer_adam)?;
        // the host weights were not kept up to date during a device run (sparse saving reads them)
        weights = Weights::new(&renderer);
        if let Some(r) = g.ctx.profile_report() {
            eprint!("{r}");
        }
    }
    check_state(step, &renderer, &renderer_adam, &scenes, &ck_dir)?;
    // outputs
    let renderer_file = job.out.join("renderer.safetensors");
    if !frozen {
        save_renderer(&renderer_file, &renderer)?;
    }
    std::fs::create_dir_all(job.out.join("volumes"))?;
    let mut summaries = vec![];
    for s in &scenes {
        if let Some(c) = &s.colour {
            write_colour_corrections(&job.out.join("colour").join(format!("{}.json", s.name)), &s.dataset, c)?;
        }
        let vf = job.out.join("volumes").join(format!("{}.safetensors", s.name));
        // sparse where it keeps at most half the bricks (checkpoints keep the training layout)
        let storage = crate::render::prune::save_volume_auto(&vf, &s.volume, &VolumeMeta { renderer_id: renderer.id.clone() }, &renderer, &weights)?;
        let last = log.rows.iter().rev().find(|r| r.scene == s.name).map(|r| r.test_psnr).unwrap_or(f64::NAN);
        summaries.push(SceneSummary {
            name: s.name.clone(),
            dataset: s.dataset.root.canonicalize().unwrap_or(s.dataset.root.clone()).display().to_string(),
            volume_file: vf.canonicalize().unwrap_or(vf.clone()).display().to_string(),
            final_test_psnr: last,
            resolution: s.volume.res,
            occupied_fraction: s.occupancy.fraction(),
            storage,
            trained_bricks_kept: s.volume.kept_fraction(),
            training_bytes: s.training_bytes(),
        });
    }
    log.write_csv(&job.out.join("log.csv")).with_context(|| format!("writing {}", job.out.join("log.csv").display()))?;
    let title = format!("{} — test PSNR vs training time", scenes.iter().map(|s| s.name.as_str()).collect::<Vec<_>>().join(", "));
    plot_psnr_vs_time(&job.out.join("psnr_vs_time.png"), &log.rows, &title)?;
    let train_seconds = secs - clock_base;
    for g in &mut stages {
        g.samples_per_second = g.live_samples as f64 / g.seconds.max(1e-9);
    }
    let summary = TrainSummary {
        budget: job.budget,
        blend: cfg.blend,
        steps: step,
        train_seconds: secs,
        eval_seconds: log.eval_seconds,
        rays,
        live_samples: live,
        marched_samples: marched,
        samples_per_second: live as f64 / train_seconds.max(1e-9),
        frozen_renderer: frozen,
        renderer_file: match &job.renderer {
            RendererSource::New => renderer_file.canonicalize().unwrap_or(renderer_file.clone()).display().to_string(),
            RendererSource::Frozen(_, p) => p.display().to_string(),
        },
        renderer_id: renderer.id.clone(),
        scenes: summaries,
        stages,
        log: log.rows.clone(),
        step_mse,
    };
    crate::io::atomic_write(&job.out.join("summary.json"), serde_json::to_string_pretty(&summary)?.as_bytes())?;
    Ok(summary)
}

/// What the user keeps when a run stops early.
fn kept(ck_dir: &Path) -> String {
    if ck_dir.join("state.json").is_file() {
        format!("nothing was written for this step; the last checkpoint in {} is intact (resume with --resume)", ck_dir.display())
    } else {
        "nothing was written".to_string()
    }
}

/// The guard before anything is written: every volume value and renderer parameter finite and
/// within `±VALUE_ABS_MAX`, optimiser moments finite. A diverged run stops here with a message
/// instead of writing (or failing halfway through writing) a checkpoint.
fn check_state(step: u64, renderer: &Renderer, renderer_adam: &AdamState, scenes: &[SceneState], ck_dir: &Path) -> anyhow::Result<()> {
    let lim = crate::math::VALUE_ABS_MAX;
    if let Some((i, x)) = crate::math::first_out_of_range(&renderer.params) {
        bail!("training diverged by step {step}: renderer parameter {i} is {x}, beyond ±{lim} (lower lr_renderer); {}", kept(ck_dir));
    }
    for s in scenes {
        if let Some((i, x)) = crate::math::first_out_of_range(&s.volume.data) {
            bail!("training diverged by step {step}: volume `{}` value {i} is {x}, beyond ±{lim} (lower lr_volume); {}", s.name, kept(ck_dir));
        }
    }
    let finite = |a: &AdamState| a.m.iter().chain(&a.v).all(|v| v.is_finite());
    if !finite(renderer_adam) || !scenes.iter().all(|s| finite(&s.adam)) {
        bail!("training diverged by step {step}: optimiser moments overflowed (lower the learning rates); {}", kept(ck_dir));
    }
    Ok(())
}

/// Scene names from dataset paths (directory names, made unique).
pub fn scene_names(paths: &[PathBuf]) -> Vec<String> {
    let mut names: Vec<String> = vec![];
    for p in paths {
        let base = p.canonicalize().unwrap_or(p.clone()).file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "scene".into());
        let base: String = base.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect();
        let mut n = base.clone();
        let mut k = 2;
        while names.contains(&n) {
            n = format!("{base}_{k}");
            k += 1;
        }
        names.push(n);
    }
    names
}

/// Does a path look like a run directory written by `train`?
pub fn is_run_dir(p: &Path) -> bool {
    p.join("volumes").is_dir()
}
