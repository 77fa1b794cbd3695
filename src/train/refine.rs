//! Refining a baked volume: a volume baked from another encoding (a hash grid, `cnerf convert --to
//! volume`) is fitted, against the frozen renderer, to that scene's own renders from a dataset's
//! training cameras. The bake samples the source's features at the volume's vertices; the fit then
//! recovers what trilinear interpolation between those vertices loses (detail finer than a voxel).
//! The dataset's held-out views, scored against their real images, measure the result.

use super::config::{SpaceChoice, Stage, TrainConfig, Until};
use super::trainer::{train_on, Budget, RendererSource, TrainJob, TrainSummary};
use crate::backend::Backend;
use crate::dataset::Dataset;
use crate::render::load::LoadedScene;
use crate::render::RenderOptions;
use crate::renderer::mlp::Weights;
use crate::renderer::Renderer;
use crate::volume::{SparseVolume, VolumeSpace};
use std::path::PathBuf;

/// What [`refine_baked`] fits.
pub struct RefineJob<'a> {
    /// The scene the volume was baked from (rendered for the targets).
    pub source: &'a LoadedScene,
    pub renderer: Renderer,
    pub renderer_file: PathBuf,
    pub baked: SparseVolume,
    /// Its training cameras give the targets' views; its images are replaced by the source's
    /// renders (its other splits are kept for scoring).
    pub dataset: Dataset,
    pub seconds: f64,
    /// The fit's run directory (log, PSNR curve, the refined volume in `volumes/`).
    pub out: PathBuf,
    pub progress: bool,
}

/// The config of a refining fit: one stage at the baked resolution and in its space, from a
/// learning rate at the end of a default run's decay (`lr_volume x lr_final_factor`, doubled; the
/// default's 0.05 would first undo what the bake got right), decaying by 4 over the budget; the
/// occupancy rebuilt at once (the bake already knows where the scene is). Everything else is the
/// default fit's.
pub fn refine_config(baked: &SparseVolume, renderer: &Renderer) -> TrainConfig {
    let d = TrainConfig::default();
    TrainConfig {
        lr_volume: 2.0 * d.lr_volume * d.lr_final_factor,
        lr_final_factor: 0.25,
        occupancy_warmup: 1,
        stages: vec![Stage::new(baked.res, Until::Share(1.0))],
        view_dependent: renderer.spec.view_dependent,
        space: match baked.space {
            VolumeSpace::Box => SpaceChoice::Box,
            VolumeSpace::Contracted { shell } => SpaceChoice::Contract { shell },
        },
        checkpoint_every_seconds: 0.0,
        ..d
    }
}

/// Render the targets (straight linear RGBA, one ray per pixel centre as training rays pass), then
/// fit the baked volume to them for `seconds` on the CPU.
pub fn refine_baked(job: RefineJob<'_>) -> anyhow::Result<TrainSummary> {
    let RefineJob { source, renderer, renderer_file, baked, mut dataset, seconds, out, progress } = job;
    anyhow::ensure!(!dataset.train.is_empty(), "{}: no training views to render the targets from", dataset.root.display());
    let weights = Weights::new(&renderer);
    let opts = RenderOptions::default();
    for f in dataset.train.iter_mut() {
        f.image = source.render_cpu(&f.camera, &weights, &opts).rgba();
    }
    let config = refine_config(&baked, &renderer);
    let name = source.name.clone();
    train_on(
        TrainJob { scenes: vec![(name, dataset)], config, budget: Budget::Seconds(seconds), renderer: RendererSource::Frozen(renderer, renderer_file), out, resume: false, progress, init_volumes: vec![baked] },
        &Backend::Cpu,
    )
}
