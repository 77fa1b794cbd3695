//! One scene being trained: its dataset, volume, optimiser state and occupancy.

use super::adam::{AdamState, RowMoments};
use crate::renderer::FEATURES;
use super::config::{HashLevels, OptimizerAtStage, TrainConfig};
use crate::dataset::Dataset;
use crate::renderer::mlp::Weights;
use crate::render::occupancy::{occupancy_cells, refresh_field_strided, refresh_occupancy, refresh_occupancy_strided};
use crate::volume::{dilate_bricks, resample_rows, Occupancy, SparseVolume, BRICK};

/// A row no gradient reached in the current step.
pub const UNTOUCHED: u32 = u32::MAX;

pub struct SceneState {
    pub name: String,
    pub dataset: Dataset,
    /// The volume in brick layout: every brick while training is dense, only the bricks near
    /// occupied cells once a stage has pruned ([`super::config::Sparsity`]).
    pub volume: SparseVolume,
    /// Adam moments of the volume (same layout as `volume.data`).
    pub adam: RowMoments<FEATURES>,
    /// Per row of `volume.data`: where its gradient sits in the step's compact gradient list, or
    /// [`UNTOUCHED`] (always, outside a step).
    pub touched: Vec<u32>,
    pub occupancy: Occupancy,
    /// Indices of the test frames used for the PSNR curve.
    pub eval_views: Vec<usize>,
    /// Per-image colour corrections of the train frames, when the run learns them.
    pub colour: Option<ColourState>,
    /// The scene's hash grid, when it is encoded by one (`encoding: Hash(..)`); `volume` then holds
    /// only the march geometry (resolution, box, space) and no features.
    pub hash: Option<super::hash_step::HashState>,
    /// The scene's MLP, when it is the NeRF baseline (`encoding: Nerf(..)`); `volume` then holds
    /// only the march geometry.
    pub nerf: Option<super::nerf_step::NerfState>,
    /// Camera counts per vertex for the coverage-weighted shell penalty
    /// (`TrainConfig::shell_opacity_cameras`), at the grid's current resolution.
    pub shell_cover: Option<std::sync::Arc<crate::render::pipeline::ShellCover>>,
    /// The running average of `volume.data` (`TrainConfig::ema_decay`).
    pub ema: Option<super::ema::VolumeEma>,
}

/// One correction per train frame ([`crate::math::colour`]) and its Adam state.
#[derive(Clone, Debug, PartialEq)]
pub struct ColourState {
    pub params: Vec<[f32; crate::math::colour::COLOUR_PARAMS]>,
    pub adam: AdamState,
}

impl ColourState {
    /// Identity corrections for `frames` images.
    pub fn identity(frames: usize) -> Self {
        Self { params: vec![crate::math::colour::COLOUR_IDENTITY; frames], adam: AdamState::new(frames * crate::math::colour::COLOUR_PARAMS) }
    }
}


impl SceneState {
    pub fn new(name: String, dataset: Dataset, volume: SparseVolume, cfg: &TrainConfig) -> Self {
        let occupancy = Occupancy::full(occupancy_cells(volume.res, cfg.occupancy_cells_max), volume.scene_box);
        let views = dataset.test.len().max(1);
        let k = cfg.eval_views.min(dataset.test.len());
        let eval_views = (0..k).map(|i| i * views / k.max(1)).collect();
        let colour = cfg.colour_correction.map(|_| ColourState::identity(dataset.train.len()));
        let mut s = Self { name, dataset, volume, adam: RowMoments::default(), touched: Vec::new(), occupancy, eval_views, colour, hash: None, nerf: None, shell_cover: None, ema: None };
        s.reset_buffers();
        s
    }

    /// Bytes held for this volume: features, Adam's moments, the per-row gradient slots and the
    /// brick index (the step's compact gradients come on top, a few MB).
    pub fn training_bytes(&self) -> usize {
        let hash = self.hash.as_ref().map_or(0, |h| h.training_bytes()) + self.nerf.as_ref().map_or(0, |n| n.training_bytes());
        hash + self.volume.bytes() + self.adam.bytes() + 4 * self.touched.len()
    }

    /// A NeRF-baseline scene: `field` encodes it; the volume is the march geometry at `res`.
    pub fn new_nerf(name: String, dataset: Dataset, field: crate::volume::nerf::NerfField, res: usize, cfg: &TrainConfig) -> Self {
        let geometry = SparseVolume::empty(res, crate::renderer::FEATURES, field.scene_box, field.space, &[0.0; crate::renderer::FEATURES]);
        let mut s = Self::new(name, dataset, geometry, cfg);
        s.nerf = Some(super::nerf_step::NerfState::new(field));
        s
    }

    /// A hash-grid scene: `grid` encodes it; the volume is the march geometry at `res` (no bricks).
    pub fn new_hash(name: String, dataset: Dataset, mut grid: crate::volume::hash::HashGrid, res: usize, cfg: &TrainConfig) -> Self {
        let last = cfg.stages.last().is_some_and(|s| s.resolution == res);
        grid.active = hash_active_levels(&grid, res, last, cfg.hash_levels);
        let geometry = SparseVolume::empty(res, crate::renderer::FEATURES, grid.scene_box, grid.space, &[0.0; crate::renderer::FEATURES]);
        let mut s = Self::new(name, dataset, geometry, cfg);
        s.hash = Some(super::hash_step::HashState::new(grid));
        s
    }

    /// Fresh optimiser state, gradient and touched flags for the current volume layout.
    pub fn reset_buffers(&mut self) {
        let n = self.volume.data.len();
        self.adam = RowMoments::new(n);
        self.touched = vec![UNTOUCHED; self.volume.rows()];
    }

    /// Upsample to `res` for the next coarse-to-fine stage. When `prune` is set, only the bricks
    /// of the new grid near an occupied occupancy cell (dilated by `prune` bricks) are kept; the
    /// others read `empty`, the renderer's empty feature.
    pub fn upsample(&mut self, res: usize, mode: OptimizerAtStage, cfg: &TrainConfig, prune: Option<usize>, empty: &[f32]) {
        if self.nerf.is_some() {
            // the MLP is resolution-free: only the march goes finer
            self.volume = SparseVolume::empty(res, self.volume.channels, self.volume.scene_box, self.volume.space, empty);
            self.occupancy = Occupancy::full(occupancy_cells(res, cfg.occupancy_cells_max), self.volume.scene_box);
            return;
        }
        if let Some(h) = &mut self.hash {
            // a hash grid keeps its table; the march goes finer and the levels up to it are read
            // (every level in the last stage)
            let last = cfg.stages.last().is_some_and(|s| s.resolution == res);
            h.grid.active = hash_active_levels(&h.grid, res, last, cfg.hash_levels);
            self.volume = SparseVolume::empty(res, self.volume.channels, self.volume.scene_box, self.volume.space, empty);
            self.occupancy = Occupancy::full(occupancy_cells(res, cfg.occupancy_cells_max), self.volume.scene_box);
            return;
        }
        let nb = res.div_ceil(BRICK);
        let keep = match prune {
            Some(dilation) => dilate_bricks(&bricks_under_occupied_cells(&self.occupancy, res), nb, dilation),
            None => vec![true; nb * nb * nb],
        };
        let src = self.volume.view();
        let new = SparseVolume::resampled_from(&src, res, &keep, empty);
        let adam = match mode {
            OptimizerAtStage::Reset => RowMoments::new(new.data.len()),
            OptimizerAtStage::Carry => {
                let (m, v) = self.adam.split();
                let m = resample_rows(&src.with_data(&m), &new);
                let v: Vec<f32> = resample_rows(&src.with_data(&v), &new).into_iter().map(|v| v.max(0.0)).collect();
                RowMoments::from_split(&m, &v, self.adam.step)
            }
        };
        self.volume = new;
        self.touched = vec![UNTOUCHED; self.volume.rows()];
        self.adam = adam;
        self.occupancy = Occupancy::full(occupancy_cells(res, cfg.occupancy_cells_max), self.volume.scene_box);
    }

    /// Make `shell_cover` match the current grid when the run weights its shell penalty by
    /// coverage and the volume is contracted (recounted after an upsampling); else drop it.
    pub fn refresh_shell_cover(&mut self, cfg: &TrainConfig) {
        let k = cfg.shell_opacity_cameras;
        if k == 0 || self.volume.space.contraction(self.volume.scene_box).is_none() || self.dataset.train.is_empty() {
            self.shell_cover = None;
            return;
        }
        if self.shell_cover.as_ref().is_some_and(|c| c.res == self.volume.res) {
            return;
        }
        let cameras: Vec<_> = self.dataset.train.iter().map(|f| f.camera).collect();
        let counts = crate::volume::coverage::camera_counts(&self.volume.view(), &crate::camera::coverage::Coverage::new(&cameras), k);
        self.shell_cover = Some(std::sync::Arc::new(crate::render::pipeline::ShellCover { res: self.volume.res, cap: k, counts }));
    }

    /// The march a training step takes through this scene's volume: the current stage's step
    /// ([`TrainConfig::step_at`]) at the current resolution, through its occupancy, in its space.
    pub fn marcher(&self, cfg: &TrainConfig) -> crate::render::march::Marcher<'_> {
        crate::render::march::Marcher::new(self.volume.scene_box, self.volume.res, cfg.step_at(self.volume.res), &self.occupancy, 4096).in_space(self.volume.space)
    }

    /// Refresh the occupancy grid from the current density: one jittered sample per cell per pass.
    pub fn refresh_occupancy(&mut self, weights: &Weights<f32>, decay: f32, threshold: f32, passes: usize, seed: u64) {
        self.refresh(weights, decay, threshold, passes, 1, 0, seed);
    }

    /// Refresh one of `stride` interleaved subsets of the cells (`phase` picks which).
    pub fn refresh_occupancy_part(&mut self, weights: &Weights<f32>, decay: f32, threshold: f32, stride: usize, phase: usize, seed: u64) {
        self.refresh(weights, decay, threshold, 1, stride, phase % stride, seed);
    }

    /// The refresh through whichever encoding the scene has.
    #[allow(clippy::too_many_arguments)]
    fn refresh(&mut self, weights: &Weights<f32>, decay: f32, threshold: f32, passes: usize, stride: usize, phase: usize, seed: u64) {
        let (geometry, res) = (self.volume.view(), self.volume.res);
        match (&self.hash, &self.nerf) {
            (Some(h), _) => refresh_field_strided(&mut self.occupancy, &geometry, &h.grid.view(res), weights, decay, threshold, passes, stride, phase, seed),
            (_, Some(n)) => {
                refresh_field_strided(&mut self.occupancy, &geometry, &n.field.view(res), weights, decay, threshold, passes, stride, phase, seed);
                // an MLP learns slowly: a refresh before it has any density would mark every cell
                // empty, and no sample (so no gradient) would ever reach it again
                if self.occupancy.fraction() == 0.0 {
                    self.occupancy = Occupancy::full(self.occupancy.cells, self.occupancy.scene_box);
                }
            }
            (None, None) if stride == 1 => refresh_occupancy(&mut self.occupancy, &geometry, weights, decay, threshold, passes, seed),
            (None, None) => refresh_occupancy_strided(&mut self.occupancy, &geometry, weights, decay, threshold, passes, stride, phase, seed),
        }
    }
}


/// Bricks of a grid of `res` vertices over the occupancy's box holding a vertex of an occupied cell
/// (a cell spans grid units `[i (R-1)/c, (i+1)(R-1)/c]` on each axis; its vertices are those from the
/// floor of the low end to the ceiling of the high end).
pub fn bricks_under_occupied_cells(occ: &Occupancy, res: usize) -> Vec<bool> {
    let (c, nb) = (occ.cells, res.div_ceil(BRICK));
    let scale = (res - 1) as f32 / c as f32;
    let span = |i: usize| -> (usize, usize) {
        let lo = ((i as f32 * scale).floor() as usize).min(res - 1);
        let hi = (((i + 1) as f32 * scale).ceil() as usize).min(res - 1);
        (lo / BRICK, hi / BRICK)
    };
    let mut hit = vec![false; nb * nb * nb];
    for (i, _) in occ.occupied.iter().enumerate().filter(|(_, &o)| o) {
        let (x, y, z) = (span(i % c), span((i / c) % c), span(i / (c * c)));
        for bz in z.0..=z.1 {
            for by in y.0..=y.1 {
                for bx in x.0..=x.1 {
                    hit[(bz * nb + by) * nb + bx] = true;
                }
            }
        }
    }
    hit
}

/// Levels of `grid` a stage marching at `res` reads: every level in the `last` stage or under
/// [`HashLevels::All`]; else those coarser than the stage's voxels.
pub fn hash_active_levels(grid: &crate::volume::hash::HashGrid, res: usize, last: bool, rule: HashLevels) -> usize {
    match rule {
        HashLevels::ByStage if !last => grid.levels_for_resolution(res),
        _ => grid.levels.len(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Aabb;

    #[test]
    fn hash_levels_by_stage_unmask_with_the_stages_and_all_reads_every_level() {
        use crate::volume::hash::{HashGrid, HashSpec};
        // levels 16, 26, 43, 70, 115, 190, 312, 512
        let g = HashGrid::random(HashSpec { max_resolution: 512, ..HashSpec::default() }, Aabb::cube(1.0), crate::volume::VolumeSpace::Box, 1e-4, 0);
        let by = |res, last| hash_active_levels(&g, res, last, HashLevels::ByStage);
        assert_eq!([by(16, false), by(32, false), by(64, false), by(128, true)], [1, 2, 3, 8]);
        assert_eq!(by(128, false), 5, "a 128 stage that is not the last reads 16..115");
        // the default, 16 to 128: levels 16, 21, 28, 39, 52, 70, 95, 128
        let d = HashGrid::random(HashSpec::default(), Aabb::cube(1.0), crate::volume::VolumeSpace::Box, 1e-4, 0);
        let by = |res, last| hash_active_levels(&d, res, last, HashLevels::ByStage);
        assert_eq!([by(16, false), by(32, false), by(64, false), by(128, true)], [1, 3, 5, 8]);
        for (res, last) in [(16, false), (64, false), (128, true)] {
            assert_eq!(hash_active_levels(&g, res, last, HashLevels::All), 8);
        }
    }

    #[test]
    fn occupied_cells_mark_the_bricks_under_them() {
        let mut occ = Occupancy::full(8, Aabb::cube(1.0));
        let mut sigma = vec![0.0; 512];
        sigma[(3 * 8 + 2) * 8 + 1] = 5.0; // cell (1, 2, 3)
        occ.update(&sigma, 0.0, 1.0);
        let hit = bricks_under_occupied_cells(&occ, 33); // 4 grid units per cell, 9 bricks per axis
        // cell 1 spans grid units 4..8 on x: bricks 1 and 2; cell 2 on y: 8..12, bricks 2 and 3; cell 3 on z: 12..16, bricks 3 and 4
        let nb = 9;
        let marked: Vec<usize> = hit.iter().enumerate().filter(|(_, &h)| h).map(|(b, _)| b).collect();
        let want: Vec<usize> = [(1, 2, 3), (2, 2, 3), (1, 3, 3), (2, 3, 3), (1, 2, 4), (2, 2, 4), (1, 3, 4), (2, 3, 4)].iter().map(|&(x, y, z)| (z * nb + y) * nb + x).collect::<std::collections::BTreeSet<_>>().into_iter().collect();
        assert_eq!(marked, want);
    }
}
