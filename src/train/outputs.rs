//! What a run writes at its end, and the summaries it returns: the renderer (unless frozen), one
//! volume per scene (sparse where that keeps at most half the bricks), per-image colour corrections,
//! `log.csv`, `psnr_vs_time.png` and `summary.json`.

use super::scene::{ColourState, SceneState};
use super::schedule::Budget;
use super::step::StepStats;
use crate::dataset::Dataset;
use crate::metrics::{plot_psnr_vs_time, LogRow, RunLog};
use crate::renderer::mlp::Weights;
use crate::renderer::{save_renderer, Renderer};
use crate::volume::VolumeMeta;
use anyhow::Context;
use serde::Serialize;
use std::path::{Path, PathBuf};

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
    /// Vertices set to the empty feature at the end because fewer than `coverage_min_cameras`
    /// training cameras see them.
    pub unseen_vertices_emptied: usize,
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
    pub step_phases: super::step::StepPhases,
    /// Seconds refreshing the occupancy grid and the empty feature.
    pub occupancy_seconds: f64,
    /// Seconds in the renderer's Adam update and weight unpacking.
    pub renderer_update_seconds: f64,
}

impl StageSummary {
    /// Count one step, with the seconds of its occupancy refresh and renderer update.
    pub fn add_step(&mut self, stats: &StepStats, occupancy_seconds: f64, renderer_update_seconds: f64) {
        self.steps += 1;
        self.live_samples += stats.live_samples as u64;
        self.marched_samples += stats.marched_samples as u64;
        self.touched_rows += stats.touched_rows as u64;
        self.step_phases += stats.phases;
        self.occupancy_seconds += occupancy_seconds;
        self.renderer_update_seconds += renderer_update_seconds;
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct TrainSummary {
    pub budget: Budget,
    /// How straight alpha was blended onto the background, for the targets and every PSNR.
    pub blend: crate::math::blend::AlphaBlend,
    /// The training rays' background for datasets with alpha (opaque ones have none).
    pub background: super::config::TrainBackground,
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

/// One train image's learnt colour correction, as `OUT/colour/<scene>.json` lists them:
/// `correct(p) = linear_to_srgb(matrix lin(p) + bias)` ([`crate::math::colour`]).
#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ColourCorrectionEntry {
    pub file: String,
    pub matrix: [[f32; 3]; 3],
    pub bias: [f32; 3],
}

fn write_colour_corrections(path: &Path, ds: &Dataset, c: &ColourState) -> anyhow::Result<()> {
    let list: Vec<ColourCorrectionEntry> = ds.train.iter().zip(&c.params).map(|(f, p)| ColourCorrectionEntry { file: f.file.display().to_string(), matrix: [[p[0], p[1], p[2]], [p[3], p[4], p[5]], [p[6], p[7], p[8]]], bias: [p[9], p[10], p[11]] }).collect();
    crate::io::atomic::create_dir_all_for(path)?;
    crate::io::atomic_write(path, serde_json::to_string_pretty(&list)?.as_bytes()).with_context(|| format!("writing {}", path.display()))
}

fn canonical(p: &Path) -> String {
    p.canonicalize().unwrap_or(p.to_path_buf()).display().to_string()
}

/// Write the renderer (unless `frozen`), the volumes and colour corrections, `log.csv` and the
/// plot; the scenes' summaries.
pub fn write_run(out: &Path, frozen: bool, renderer: &Renderer, weights: &Weights<f32>, scenes: &[SceneState], log: &RunLog) -> anyhow::Result<(PathBuf, Vec<SceneSummary>)> {
    let renderer_file = out.join("renderer.safetensors");
    if !frozen {
        save_renderer(&renderer_file, renderer)?;
    }
    std::fs::create_dir_all(out.join("volumes"))?;
    let mut summaries = vec![];
    for s in scenes {
        if let Some(c) = &s.colour {
            write_colour_corrections(&out.join("colour").join(format!("{}.json", s.name)), &s.dataset, c)?;
        }
        let vf = out.join("volumes").join(format!("{}.safetensors", s.name));
        let meta = VolumeMeta { renderer_id: renderer.id.clone() };
        let storage = match &s.hash {
            None if s.nerf.is_some() => {
                let n = &s.nerf.as_ref().expect("nerf").field;
                crate::volume::save_nerf_field(&vf, n, &meta, s.volume.res)?;
                crate::volume::VolumeStorage::Mlp { params: n.params.len() }
            }
            Some(h) => {
                crate::volume::save_hash_grid(&vf, &h.grid, &meta, s.volume.res)?;
                crate::volume::VolumeStorage::Hash { bytes: h.grid.bytes() }
            }
            // sparse where it keeps at most half the bricks (checkpoints keep the training layout)
            None => crate::render::prune::save_volume_auto(&vf, &s.volume, &meta, renderer, weights)?,
        };
        let last = log.rows.iter().rev().find(|r| r.scene == s.name).map(|r| r.test_psnr).unwrap_or(f64::NAN);
        summaries.push(SceneSummary {
            name: s.name.clone(),
            dataset: canonical(&s.dataset.root),
            volume_file: canonical(&vf),
            final_test_psnr: last,
            resolution: s.volume.res,
            occupied_fraction: s.occupancy.fraction(),
            storage,
            trained_bricks_kept: s.volume.kept_fraction(),
            training_bytes: s.training_bytes(),
            unseen_vertices_emptied: 0,
        });
    }
    log.write_csv(&out.join("log.csv")).with_context(|| format!("writing {}", out.join("log.csv").display()))?;
    let title = format!("{} — test PSNR vs training time", scenes.iter().map(|s| s.name.as_str()).collect::<Vec<_>>().join(", "));
    plot_psnr_vs_time(&out.join("psnr_vs_time.png"), &log.rows, &title)?;
    Ok((renderer_file, summaries))
}

/// Write `summary.json`.
pub fn write_summary(out: &Path, summary: &TrainSummary) -> anyhow::Result<()> {
    crate::io::atomic_write(&out.join("summary.json"), serde_json::to_string_pretty(summary)?.as_bytes())?;
    Ok(())
}

/// The renderer file a run's volumes belong to, as `summary.json` names it.
pub fn renderer_file_name(new_file: &Path, frozen_from: Option<&Path>) -> String {
    match frozen_from {
        None => canonical(new_file),
        Some(p) => p.display().to_string(),
    }
}
