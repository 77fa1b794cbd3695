//! The training loop: coarse-to-fine stages under a step or wall-clock budget, several scenes with
//! one shared renderer (rounds of `steps_per_round` on one drawn scene), or one new volume against a
//! frozen renderer.
//!
//! The loop reads in one screen; its parts live beside it: the clock ([`super::clock`]), the
//! schedule ([`super::schedule`]), evaluation ([`super::evaluation`]), checkpoints
//! ([`super::checkpoint`]), the step behind one interface for the CPU and wgpu
//! ([`super::backend`]), and the outputs ([`super::outputs`]).

use super::adam::AdamState;
use super::backend::{for_backend, Diverged, StepBackend};
use super::checkpoint::{self, CheckpointState};
use super::clock::RunClock;
use super::config::TrainConfig;
use super::evaluation::Evaluation;
use super::outputs::{renderer_file_name, write_run, write_summary, StageSummary};
use super::progress::Progress;
use super::scene::{SceneState};
use super::schedule::{Refresh, Schedule, SceneRounds, StagePosition};
use crate::backend::Backend;
use crate::metrics::RunLog;
use crate::render::occupancy::{occupancy_cells, occupancy_density_threshold};
use crate::renderer::mlp::Weights;
use crate::renderer::{Renderer, RendererSpec};
use crate::volume::{DenseVolume, Occupancy, SparseVolume};
use anyhow::{bail, Context};
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::time::Instant;

pub use super::outputs::{ColourCorrectionEntry, SceneSummary, TrainSummary};
pub use super::schedule::Budget;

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
    pub scenes: Vec<(String, crate::dataset::Dataset)>,
    pub config: TrainConfig,
    pub budget: Budget,
    pub renderer: RendererSource,
    pub out: PathBuf,
    pub resume: bool,
    pub progress: bool,
    /// Volumes to start from instead of random ones, one per scene (empty: random): a fit that
    /// refines a volume made otherwise (a baked hash grid). Each must have the first stage's
    /// resolution and the space the scene's dataset resolves to.
    pub init_volumes: Vec<SparseVolume>,
}

/// [`train_on`] the CPU backend.
pub fn train(job: TrainJob) -> anyhow::Result<TrainSummary> {
    train_on(job, &Backend::Cpu)
}

/// The run's state that checkpoints carry: the renderer, its Adam state and the scenes.
struct Model {
    renderer: Renderer,
    renderer_adam: AdamState,
    scenes: Vec<SceneState>,
}

/// A new renderer and volumes at the first stage's resolution, or the checkpoint's when resuming.
fn start(job: &mut TrainJob, ck_dir: &Path) -> anyhow::Result<(Model, CheckpointState)> {
    let cfg = &job.config;
    let frozen = matches!(job.renderer, RendererSource::Frozen(..));
    let mut renderer = match &job.renderer {
        RendererSource::New => Renderer::<f32>::init(RendererSpec { view_dependent: cfg.view_dependent }, cfg.seed),
        RendererSource::Frozen(r, _) => r.clone(),
    };
    let res0 = cfg.stages[0].resolution;
    let init = std::mem::take(&mut job.init_volumes);
    if !init.is_empty() {
        if cfg.encoding != crate::train::config::EncodingChoice::Volume {
            bail!("init_volumes: a run of another encoding cannot start from feature volumes");
        }
        if init.len() != job.scenes.len() {
            bail!("init_volumes: expected one feature volume per scene ({} scenes, {} volumes)", job.scenes.len(), init.len());
        }
        if let Some(v) = init.iter().find(|v| v.res != res0) {
            bail!("init_volumes: a {}^3 volume cannot start a run whose first stage is {res0}^3", v.res);
        }
        if let Some(((name, ds), v)) = job.scenes.iter().zip(&init).find(|((_, ds), v)| v.space != cfg.space.resolve(ds.has_alpha)) {
            bail!("init_volumes: the volume for {name} spans {:?}, the run gives {} {:?}", v.space, ds.root.display(), cfg.space.resolve(ds.has_alpha));
        }
    }
    let mut init = init.into_iter();
    let mut scenes: Vec<SceneState> = std::mem::take(&mut job.scenes)
        .into_iter()
        .enumerate()
        .map(|(i, (name, ds))| {
            if let Some(v) = init.next() {
                return SceneState::new(name, ds, v, cfg);
            }
            let space = cfg.space.resolve(ds.has_alpha);
            if let Some(spec) = cfg.encoding.nerf_spec() {
                let field = crate::volume::nerf::NerfField::random(spec, crate::renderer::FEATURES, space.grid_box(ds.scene_box), space, cfg.init_scale, cfg.seed.wrapping_add(1 + i as u64));
                return SceneState::new_nerf(name, ds, field, res0, cfg);
            }
            if let Some(spec) = cfg.encoding.hash_spec() {
                let grid = crate::volume::hash::HashGrid::random(spec, space.grid_box(ds.scene_box), space, cfg.hash_init_scale, cfg.seed.wrapping_add(1 + i as u64));
                return SceneState::new_hash(name, ds, grid, res0, cfg);
            }
            let mut v = DenseVolume::random(res0, crate::renderer::FEATURES, space.grid_box(ds.scene_box), cfg.init_scale, cfg.seed.wrapping_add(1 + i as u64));
            v.space = space;
            SceneState::new(name, ds, SparseVolume::full(&v, &[0.0; crate::renderer::FEATURES]), cfg)
        })
        .collect();
    let mut renderer_adam = AdamState::new(renderer.params.len());
    let mut st = CheckpointState { step: 0, seconds: 0.0, stage: 0, stage_start_step: 0, stage_start_seconds: 0.0, renderer_adam_step: 0, scenes: scenes.iter().map(|s| s.name.clone()).collect(), dir: None };
    if job.resume {
        let (s, r, a) = checkpoint::load(ck_dir, &mut scenes).with_context(|| format!("resuming from {}", ck_dir.display()))?;
        if frozen && r.id != renderer.id {
            bail!("checkpoint renderer {} differs from the frozen renderer {}", r.id, renderer.id);
        }
        renderer = r;
        renderer_adam = a;
        st = s;
        for sc in scenes.iter_mut() {
            sc.occupancy = Occupancy::full(occupancy_cells(sc.volume.res, cfg.occupancy_cells_max), sc.volume.scene_box);
        }
        eprintln!("resumed from {} at step {} ({:.1} s)", ck_dir.display(), st.step, st.seconds);
    }
    Ok((Model { renderer, renderer_adam, scenes }, st))
}

/// Move to stage `st.stage + 1` at `step`: upsample every scene (sparse from the config's
/// resolution on) and, after the warm-up, rebuild its occupancy.
#[allow(clippy::too_many_arguments)]
fn next_stage(st: &mut CheckpointState, step: u64, secs: f64, model: &mut Model, backend: &mut dyn StepBackend, weights: &Weights<f32>, cfg: &TrainConfig, rng: &mut impl Rng) -> anyhow::Result<()> {
    st.stage += 1;
    st.stage_start_step = step;
    st.stage_start_seconds = secs;
    let res = cfg.stages[st.stage].resolution;
    // before the occupancy warm-up every cell is occupied, and every brick is kept
    let prune = cfg.sparse.filter(|sp| res >= sp.from_resolution).map(|sp| sp.dilation);
    let empty = crate::renderer::empty::empty_feature(&model.renderer).feature;
    // what the coarse stage left where few cameras look is not carried into the finer grid
    empty_unseen_at(model, backend, cfg.coverage_min_cameras_stages)?;
    clean_unneeded(model, backend, cfg)?;
    for (idx, s) in model.scenes.iter_mut().enumerate() {
        backend.upsample(idx, s, res, cfg, prune, &empty)?;
        // the running average restarts with the finer volume
        s.ema = None;
        if step >= cfg.occupancy_warmup {
            let thr = training_occupancy_threshold(cfg, s.volume.voxel_size());
            backend.refresh_occupancy(idx, s, weights, 0.0, thr, Refresh::All { passes: 2 }, rng.random())?;
        }
    }
    Ok(())
}

/// `ema_decay`: every volume and the renderer take their running averages, caught up to the last
/// step; whether the renderer changed (its weights must be rebuilt).
fn keep_averages(model: &mut Model, renderer_ema: &mut Option<(u64, Vec<f32>)>) -> bool {
    for s in model.scenes.iter_mut() {
        if let Some(e) = s.ema.take() {
            let mut averaged = e.finish(&s.volume.data, s.adam.step);
            // the empty slot holds the renderer's empty feature, set by occupancy refreshes and not
            // by Adam: it keeps its live value
            use crate::volume::{BRICK3, EMPTY_SLOT};
            let n = BRICK3 * s.volume.channels;
            let empty = EMPTY_SLOT as usize * n..(EMPTY_SLOT as usize + 1) * n;
            averaged[empty.clone()].copy_from_slice(&s.volume.data[empty]);
            s.volume.data = averaged;
        }
    }
    match renderer_ema.take() {
        Some((_, e)) => {
            model.renderer.params = e;
            true
        }
        None => false,
    }
}

/// `cfg.clean_at_stages`: in every volume scene, empty the vertex groups the training photos do
/// not need ([`crate::render::needed`]), on the CPU backend.
fn clean_unneeded(model: &mut Model, steps: &mut dyn StepBackend, cfg: &TrainConfig) -> anyhow::Result<()> {
    if cfg.clean_at_stages == 0 {
        return Ok(());
    }
    if !steps.trains_host_volume() {
        eprintln!("clean_at_stages: not on wgpu yet (the volumes stay on the device); skipped");
        return Ok(());
    }
    let weights = Weights::new(&model.renderer);
    let empty = crate::renderer::empty::empty_feature(&model.renderer).feature;
    for (idx, s) in model.scenes.iter_mut().enumerate() {
        if s.hash.is_some() || s.nerf.is_some() || s.dataset.train.is_empty() {
            continue;
        }
        let opts = crate::render::needed::NeedOptions { group: cfg.clean_at_stages, stride: 4, step_per_voxel: cfg.step_at(s.volume.res), blend: cfg.blend, bg: s.dataset.background, ..Default::default() };
        let map = crate::render::needed::assess(&s.volume.view(), &weights, &s.occupancy, &s.dataset.train, &opts);
        let keep = map.keep_mask(s.volume.res);
        let n = steps.empty_unseen(idx, s, &keep, &empty)?;
        let (weighted, dropped) = map.counts();
        eprintln!("  {}: cleaned at {}^3: {dropped} of {weighted} groups unneeded, {n} vertices emptied", s.name, s.volume.res);
    }
    Ok(())
}

/// The end of training: [`empty_unseen_at`] `cfg.coverage_min_cameras`.
fn empty_unseen(model: &mut Model, steps: &mut dyn StepBackend, cfg: &TrainConfig) -> anyhow::Result<Vec<usize>> {
    empty_unseen_at(model, steps, cfg.coverage_min_cameras)
}

/// In every volume scene, the vertices that fewer than `min_cameras` of its training cameras see
/// ([`crate::volume::coverage`]) get the renderer's empty feature (0: none). How many changed, per
/// scene (0 for hash grids and NeRF fields).
fn empty_unseen_at(model: &mut Model, steps: &mut dyn StepBackend, min_cameras: usize) -> anyhow::Result<Vec<usize>> {
    let mut out = vec![0; model.scenes.len()];
    if min_cameras == 0 {
        return Ok(out);
    }
    // the empty feature of the renderer as trained so far (on wgpu the host copy lags behind)
    steps.read_renderer(&mut model.renderer)?;
    let empty = crate::renderer::empty::empty_feature(&model.renderer).feature;
    for (idx, s) in model.scenes.iter_mut().enumerate() {
        if s.hash.is_some() || s.nerf.is_some() || s.dataset.train.is_empty() {
            continue;
        }
        let cameras: Vec<_> = s.dataset.train.iter().map(|f| f.camera).collect();
        let seen = crate::volume::coverage::seen_by_at_least(&s.volume.view(), &crate::camera::coverage::Coverage::new(&cameras), min_cameras);
        out[idx] = steps.empty_unseen(idx, s, &seen, &empty)?;
    }
    Ok(out)
}

/// Train on a backend. On wgpu the renderer, the volumes and their optimiser state stay on the
/// device for the whole run; they are read back for checkpoints and the outputs.
pub fn train_on(mut job: TrainJob, backend: &Backend) -> anyhow::Result<TrainSummary> {
    job.config.validate().map_err(|e| anyhow::anyhow!("training config: {e}"))?;
    if job.scenes.is_empty() {
        bail!("no datasets given");
    }
    if matches!(job.renderer, RendererSource::Frozen(..)) && job.config.encoding.nerf_spec().is_some() {
        bail!("encoding Nerf cannot be fitted: the NeRF baseline is an MLP per scene trained with its own head, a baseline for error against time, with no voxels to edit; fit a feature volume (the default) or a hash grid (--encoding hash)");
    }
    let ck_dir = job.out.join("checkpoint");
    let (mut model, mut st) = start(&mut job, &ck_dir)?;
    let cfg = &job.config;
    let frozen = matches!(job.renderer, RendererSource::Frozen(..));
    std::fs::create_dir_all(&job.out).with_context(|| format!("creating {}", job.out.display()))?;
    let mut steps = for_backend(backend, cfg, &mut model.scenes, &model.renderer, &model.renderer_adam)?;
    let schedule = Schedule { cfg, budget: job.budget };
    let mut weights = Weights::new(&model.renderer);
    if cfg.ema_decay.is_some() && !steps.trains_host_volume() {
        bail!("ema_decay: the CPU backend only (the wgpu trainer keeps the volumes on the device)");
    }
    // the renderer's running average (`ema_decay`; not kept in checkpoints)
    let mut renderer_ema: Option<(u64, Vec<f32>)> = None;
    let mut log = RunLog::default();
    if job.resume {
        // continue the curve: the rows logged up to the checkpoint
        if let Some(rows) = RunLog::read_csv(&job.out.join("log.csv")) {
            log.rows = rows.into_iter().filter(|r| r.step <= st.step).collect();
        }
    }
    let mut eval = Evaluation::new(cfg, st.seconds, log, job.out.join("log.csv"));
    let mut rng = rand_pcg::Pcg64::seed_from_u64(cfg.seed ^ 0xc0ffee ^ st.step);
    let mut next_ck = st.seconds + cfg.checkpoint_every_seconds;
    let mut rounds = SceneRounds::new(cfg.steps_per_round);
    let progress = Progress::new(job.progress);
    let mut clock = RunClock::starting_at(st.seconds);
    let (first_step, mut step) = (st.step, st.step);
    let mut secs: f64;
    let (mut rays, mut live, mut marched, mut step_mse) = (0u64, 0u64, 0u64, Vec::new());
    let mut stages = vec![StageSummary { resolution: cfg.stages[st.stage].resolution, ..Default::default() }];
    let mut stage_clock = clock.base();
    let mut emptied: Option<Vec<usize>> = None;
    // the config of the next step: `cfg` with its rays per step grown ([`TrainConfig::rays_at`])
    let mut step_cfg = cfg.clone();
    loop {
        secs = clock.seconds();
        stages.last_mut().expect("a stage").seconds = secs - stage_clock;
        let budget_done = schedule.budget_done(step, secs);
        if budget_done && emptied.is_none() {
            // before the last evaluation and the checkpoint, so both see the volume as it is saved
            if keep_averages(&mut model, &mut renderer_ema) {
                weights = Weights::new(&model.renderer);
            }
            emptied = Some(empty_unseen(&mut model, &mut *steps, cfg)?);
        }
        // evaluation and checkpoints, with the clock paused
        if eval.due(secs, budget_done) && step > 0 {
            let (r, dt) = clock.paused(|| eval.run(secs, step, &model.scenes, &*steps, &weights, cfg, &progress));
            r?;
            eval.log.eval_seconds += dt;
        }
        if (cfg.checkpoint_every_seconds > 0.0 && secs >= next_ck) || budget_done {
            let (r, _) = clock.paused(|| -> anyhow::Result<()> {
                (st.step, st.seconds, st.renderer_adam_step) = (step, secs, model.renderer_adam.step);
                steps.sync_host(&mut model.scenes, &mut model.renderer, &mut model.renderer_adam)?;
                check_state(step, &model, &ck_dir)?;
                checkpoint::save(&ck_dir, &st, &model.renderer, &model.renderer_adam, &model.scenes)?;
                if !budget_done {
                    steps.release_host(&mut model.scenes);
                }
                Ok(())
            });
            r?;
            next_ck = secs + cfg.checkpoint_every_seconds;
        }
        if budget_done {
            break;
        }
        let at = StagePosition { stage: st.stage, start_step: st.stage_start_step, start_seconds: st.stage_start_seconds };
        if schedule.stage_over(&at, step, secs) {
            if st.stage + 1 >= cfg.stages.len() {
                break;
            }
            next_stage(&mut st, step, secs, &mut model, &mut *steps, &weights, cfg, &mut rng)?;
            stages.push(StageSummary { resolution: cfg.stages[st.stage].resolution, ..Default::default() });
            stage_clock = secs;
            continue;
        }
        let current = rounds.next(&mut rng, model.scenes.len());
        let s = &mut model.scenes[current];
        let t_occ = Instant::now();
        if let Some(which) = schedule.occupancy_refresh(step) {
            if !frozen && steps.trains_host_volume() && s.volume.brick_count() < s.volume.index.len() {
                // absent bricks read the empty feature of the renderer as it is now
                s.volume.set_empty_feature(&crate::renderer::empty::empty_feature(&model.renderer).feature);
            }
            let thr = training_occupancy_threshold(cfg, s.volume.voxel_size());
            steps.refresh_occupancy(current, s, &weights, cfg.occupancy_decay, thr, which, rng.random())?;
        }
        let occ_seconds = t_occ.elapsed().as_secs_f64();
        if let Some(d) = cfg.ema_decay {
            // (re)started with the volume: at the run's start, on resuming (checkpoints do not keep
            // it), and after each upsampling (`next_stage` drops it; bricks change only there)
            if s.hash.is_none() && s.nerf.is_none() && s.ema.is_none() {
                s.ema = Some(super::ema::VolumeEma::new(&s.volume.data, s.adam.step, d));
            }
        }
        let decay = schedule.lr_decay(step, secs);
        step_cfg.rays_per_batch = cfg.rays_at(step);
        let stats = steps.step(current, s, &weights, &step_cfg, cfg.lr_volume * decay, rng.random(), frozen)?;
        step_mse.push(stats.mse);
        if !stats.loss.is_finite() {
            bail!("training diverged at step {step}: loss is {} (lower the learning rates); {}", stats.loss, kept(&ck_dir));
        }
        if stats.volume_out_of_range {
            bail!("training diverged at step {step}: volume `{}` has values beyond the supported ±{} (lower lr_volume); {}", s.name, crate::math::VALUE_ABS_MAX, kept(&ck_dir));
        }
        let t_update = Instant::now();
        if !frozen {
            if let Err(e) = steps.update_renderer(&mut model.renderer, &mut model.renderer_adam, &mut weights, cfg.lr_renderer * decay) {
                match e.downcast::<Diverged>() {
                    Ok(d) => bail!("training diverged at step {step}: {d}; {}", kept(&ck_dir)),
                    Err(e) => return Err(e),
                }
            }
            if let Some(d) = cfg.ema_decay {
                let (n, e) = renderer_ema.get_or_insert_with(|| (0, model.renderer.params.clone()));
                *n += 1;
                super::ema::blend_step(e, &model.renderer.params, super::ema::warm_decay(d, *n));
            }
        }
        stages.last_mut().expect("a stage").add_step(&stats, occ_seconds, t_update.elapsed().as_secs_f64());
        step += 1;
        eval.record_loss(stats.mse);
        (rays, live, marched) = (rays + stats.rays as u64, live + stats.live_samples as u64, marched + stats.marched_samples as u64);
        if step % 8 == 0 {
            let train_s = (secs - clock.base().min(secs)).max(1e-9);
            progress.update(schedule.progress(step, secs), model.scenes[current].volume.res, stats.mse, eval.last_psnr, (step - first_step) as f64 / train_s, live as f64 / train_s);
        }
    }
    progress.finish();
    let emptied = match emptied {
        Some(e) => e,
        None => {
            keep_averages(&mut model, &mut renderer_ema);
            empty_unseen(&mut model, &mut *steps, cfg)?
        }
    };
    steps.finish(&mut model.scenes, &mut model.renderer, &mut model.renderer_adam)?;
    // the host weights were not kept up to date during a device run (sparse saving reads them)
    weights = Weights::new(&model.renderer);
    check_state(step, &model, &ck_dir)?;
    let (renderer_file, mut scenes) = write_run(&job.out, frozen, &model.renderer, &weights, &model.scenes, &eval.log)?;
    for (s, n) in scenes.iter_mut().zip(emptied) {
        s.unseen_vertices_emptied = n;
    }
    let train_seconds = secs - clock.base();
    for g in &mut stages {
        g.samples_per_second = g.live_samples as f64 / g.seconds.max(1e-9);
    }
    let summary = TrainSummary {
        budget: job.budget,
        blend: cfg.blend,
        background: cfg.background,
        steps: step,
        train_seconds: secs,
        eval_seconds: eval.log.eval_seconds,
        rays,
        live_samples: live,
        marched_samples: marched,
        samples_per_second: live as f64 / train_seconds.max(1e-9),
        frozen_renderer: frozen,
        renderer_file: renderer_file_name(&renderer_file, match &job.renderer {
            RendererSource::New => None,
            RendererSource::Frozen(_, p) => Some(p),
        }),
        renderer_id: model.renderer.id.clone(),
        scenes,
        stages,
        log: eval.log.rows.clone(),
        step_mse,
    };
    write_summary(&job.out, &summary)?;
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
fn check_state(step: u64, model: &Model, ck_dir: &Path) -> anyhow::Result<()> {
    let Model { renderer, renderer_adam, scenes } = model;
    let lim = crate::math::VALUE_ABS_MAX;
    if let Some((i, x)) = crate::math::first_out_of_range(&renderer.params) {
        bail!("training diverged by step {step}: renderer parameter {i} is {x}, beyond ±{lim} (lower lr_renderer); {}", kept(ck_dir));
    }
    for s in scenes {
        if let Some((i, x)) = s.nerf.as_ref().and_then(|n| crate::math::first_out_of_range(&n.field.params)) {
            bail!("training diverged by step {step}: NeRF MLP `{}` parameter {i} is {x}, beyond ±{lim} (lower lr_volume); {}", s.name, kept(ck_dir));
        }
        if let Some((i, x)) = s.hash.as_ref().and_then(|h| crate::math::first_out_of_range(&h.grid.data)) {
            bail!("training diverged by step {step}: hash grid `{}` value {i} is {x}, beyond ±{lim} (lower lr_volume); {}", s.name, kept(ck_dir));
        }
        if let Some((i, x)) = crate::math::first_out_of_range(&s.volume.data) {
            bail!("training diverged by step {step}: volume `{}` value {i} is {x}, beyond ±{lim} (lower lr_volume); {}", s.name, kept(ck_dir));
        }
    }
    let finite = |a: &AdamState| a.m.iter().chain(&a.v).all(|v| v.is_finite());
    if !finite(renderer_adam) || !scenes.iter().all(|s| s.adam.is_finite() && s.hash.as_ref().is_none_or(|h| finite(&h.adam)) && s.nerf.as_ref().is_none_or(|n| finite(&n.adam))) {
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

/// The density a cell must reach to count as occupied in training: `cfg.occupancy_alpha` over
/// half a voxel of size `voxel`, whatever `cfg.step_per_voxel` is, so that a render's occupancy
/// ([`crate::render::load::render_occupancy_threshold`]) keeps what training marched.
pub fn training_occupancy_threshold(cfg: &TrainConfig, voxel: f32) -> f32 {
    occupancy_density_threshold(cfg.occupancy_alpha, voxel)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Training's occupancy and a render's agree on which density is occupied at every marching
    /// step: a run trained at `step_per_voxel: 1.0` used to keep density at half the render's
    /// threshold, and the render skipped it.
    #[test]
    fn training_and_render_occupancy_share_one_density_threshold_at_any_step() {
        let voxel = 2.0 / 127.0;
        for step in [0.25, 0.5, 1.0, 1.5] {
            let cfg = TrainConfig { step_per_voxel: step, ..TrainConfig::default() };
            assert_eq!(cfg.occupancy_alpha, crate::render::load::RENDER_OCCUPANCY_ALPHA);
            assert_eq!(training_occupancy_threshold(&cfg, voxel), crate::render::load::render_occupancy_threshold(voxel), "step {step}");
        }
        // and it is alpha over half a voxel: sigma * voxel / 2 = -ln(1 - alpha)
        let sigma = crate::render::load::render_occupancy_threshold(voxel);
        assert!((1.0 - (-sigma * 0.5 * voxel).exp() - crate::render::load::RENDER_OCCUPANCY_ALPHA).abs() < 1e-6);
    }
}
