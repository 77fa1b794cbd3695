//! One scene being trained: its dataset, volume, optimiser state and occupancy.

use super::adam::AdamState;
use super::config::{OptimizerAtStage, TrainConfig};
use crate::dataset::Dataset;
use crate::renderer::mlp::Weights;
use crate::renderer::{MlpBatch, FEATURES};
use crate::volume::{gather_fixed, resample, DenseVolume, Occupancy};
use glam::Vec3;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

pub struct SceneState {
    pub name: String,
    pub dataset: Dataset,
    pub volume: DenseVolume,
    /// Adam moments of the volume (same layout as `volume.data`).
    pub adam: AdamState,
    /// Gradient buffer; entries are zero except during a step.
    pub grad: Vec<f32>,
    /// Per vertex: touched by the current step.
    pub touched: Vec<bool>,
    pub occupancy: Occupancy,
    /// Indices of the test frames used for the PSNR curve.
    pub eval_views: Vec<usize>,
}

/// Occupancy cells for a volume resolution: one cell per voxel, at most `max` per axis.
pub fn occupancy_cells(res: usize, max: usize) -> usize {
    (res - 1).clamp(1, max.max(1))
}

impl SceneState {
    pub fn new(name: String, dataset: Dataset, volume: DenseVolume, cfg: &TrainConfig) -> Self {
        let n = volume.data.len();
        let occupancy = Occupancy::full(occupancy_cells(volume.res, cfg.occupancy_cells_max), volume.scene_box);
        let views = dataset.test.len().max(1);
        let k = cfg.eval_views.min(dataset.test.len());
        let eval_views = (0..k).map(|i| i * views / k.max(1)).collect();
        let vc = volume.vertex_count();
        Self { name, dataset, volume, adam: AdamState::new(n), grad: vec![0.0; n], touched: vec![false; vc], occupancy, eval_views }
    }

    /// Upsample to `res` for the next coarse-to-fine stage.
    pub fn upsample(&mut self, res: usize, mode: OptimizerAtStage, cfg: &TrainConfig) {
        let old = self.volume.res;
        self.volume = self.volume.resampled(res);
        let n = self.volume.data.len();
        match mode {
            OptimizerAtStage::Reset => self.adam = AdamState::new(n),
            OptimizerAtStage::Carry => {
                self.adam.m = resample(&self.adam.m, old, FEATURES, res);
                self.adam.v = resample(&self.adam.v, old, FEATURES, res).into_iter().map(|v| v.max(0.0)).collect();
            }
        }
        self.grad = vec![0.0; n];
        self.touched = vec![false; self.volume.vertex_count()];
        self.occupancy = Occupancy::full(occupancy_cells(res, cfg.occupancy_cells_max), self.volume.scene_box);
    }

    /// Refresh the occupancy grid from the current density: one jittered sample per cell per pass.
    pub fn refresh_occupancy(&mut self, weights: &Weights<f32>, decay: f32, threshold: f32, passes: usize, seed: u64) {
        refresh_occupancy(&mut self.occupancy, &self.volume, weights, decay, threshold, passes, seed);
    }

    /// Refresh one of `stride` interleaved subsets of the cells (`phase` picks which).
    pub fn refresh_occupancy_part(&mut self, weights: &Weights<f32>, decay: f32, threshold: f32, stride: usize, phase: usize, seed: u64) {
        refresh_occupancy_strided(&mut self.occupancy, &self.volume, weights, decay, threshold, 1, stride, phase % stride, seed);
    }
}

thread_local! {
    static OCC_WORK: std::cell::RefCell<MlpBatch<f32>> = std::cell::RefCell::new(MlpBatch::default());
}

/// Density at one jittered point per cell, folded into the occupancy grid `passes` times.
pub fn refresh_occupancy(occ: &mut Occupancy, volume: &DenseVolume, weights: &Weights<f32>, decay: f32, threshold: f32, passes: usize, seed: u64) {
    refresh_occupancy_strided(occ, volume, weights, decay, threshold, passes, 1, 0, seed);
}

/// [`refresh_occupancy`] over the cells `phase, phase + stride, ...` only.
#[allow(clippy::too_many_arguments)]
pub fn refresh_occupancy_strided(occ: &mut Occupancy, volume: &DenseVolume, weights: &Weights<f32>, decay: f32, threshold: f32, passes: usize, stride: usize, phase: usize, seed: u64) {
    let cells = occ.strided_count(stride, phase);
    for pass in 0..passes {
        let chunk = 4096;
        let occ_ref = &*occ;
        let sigma: Vec<f32> = (0..cells.div_ceil(chunk))
            .into_par_iter()
            .map(|c| OCC_WORK.with_borrow_mut(|m| {
                let mut rng = rand_pcg::Pcg64::seed_from_u64(seed ^ ((pass as u64) << 40) ^ (c as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
                let (a, b) = (c * chunk, ((c + 1) * chunk).min(cells));
                m.feat.clear();
                m.feat.extend((a..b).map(|i| {
                    let jitter = Vec3::new(rng.random(), rng.random(), rng.random());
                    let g = volume.grid_from_world(occ_ref.cell_point(phase + i * stride, jitter));
                    gather_fixed::<f32, FEATURES>(&volume.data, volume.res, [g.x, g.y, g.z])
                }));
                m.density_forward(weights);
                m.sigma.clone()
            }))
            .flatten()
            .collect();
        occ.update_strided(&sigma, stride, phase, if pass == 0 { decay } else { 1.0 }, threshold);
    }
}

/// The jittered grid-unit points [`refresh_occupancy_strided`] evaluates in pass `pass` (same
/// generator and order), for backends that evaluate the density elsewhere.
pub fn occupancy_points(occ: &Occupancy, volume: &DenseVolume, pass: usize, stride: usize, phase: usize, seed: u64) -> Vec<[f32; 3]> {
    let cells = occ.strided_count(stride, phase);
    let chunk = 4096;
    let mut out = Vec::with_capacity(cells);
    for c in 0..cells.div_ceil(chunk) {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed ^ ((pass as u64) << 40) ^ (c as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
        let (a, b) = (c * chunk, ((c + 1) * chunk).min(cells));
        out.extend((a..b).map(|i| {
            let jitter = Vec3::new(rng.random(), rng.random(), rng.random());
            volume.grid_from_world(occ.cell_point(phase + i * stride, jitter)).to_array()
        }));
    }
    out
}

/// Density threshold for an alpha of `alpha` over one step `dt`: `-ln(1 - alpha) / dt`.
pub fn occupancy_threshold(alpha: f32, dt: f32) -> f32 {
    -(1.0 - alpha).ln() / dt
}
