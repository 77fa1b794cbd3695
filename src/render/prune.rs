//! Leaving out what a scene does not need on disk: a volume is saved sparse (only the bricks near
//! anything with density, see `volume::SparseVolume`) when that keeps at most
//! [`SPARSE_MAX_KEPT`] of its bricks, dense otherwise.

use super::load::render_occupancy_threshold;
use crate::renderer::empty::empty_feature;
use crate::renderer::mlp::{densities, Weights};
use crate::renderer::{Renderer, FEATURES};
use crate::volume::{dilate_bricks, save_sparse_volume, save_volume, DenseVolume, GridView, SparseVolume, VolumeFileError, VolumeMeta, VolumeStorage, BRICK3};
use rayon::prelude::*;
use std::borrow::Cow;
use std::path::Path;

/// Largest fraction of kept bricks at which a volume is stored sparse.
pub const SPARSE_MAX_KEPT: f64 = 0.5;
/// Bricks are kept around vertices denser than this fraction of the render occupancy threshold.
pub const PRUNE_THRESHOLD_FRACTION: f32 = 1.0;
/// Bricks kept around each occupied brick, per direction.
pub const PRUNE_DILATION: usize = 1;

/// The renderer's density at every row of a grid (for a dense grid: every vertex, dense vertex
/// order).
pub fn row_densities(v: &GridView<'_, f32>, w: &Weights<f32>) -> Vec<f32> {
    assert_eq!(v.channels, FEATURES);
    v.data
        .par_chunks(4096 * FEATURES)
        .flat_map_iter(|chunk| {
            let feats: Vec<[f32; FEATURES]> = chunk.chunks_exact(FEATURES).map(|c| <[f32; FEATURES]>::try_from(c).expect("F values")).collect();
            densities(w, &feats)
        })
        .collect()
}

/// The renderer's density at every vertex (dense vertex order).
pub fn vertex_densities(v: &DenseVolume, w: &Weights<f32>) -> Vec<f32> {
    row_densities(&v.view(), w)
}

/// Density below which a vertex does not keep its brick: the density at which half a voxel step
/// reaches alpha [`super::load::RENDER_OCCUPANCY_ALPHA`], times [`PRUNE_THRESHOLD_FRACTION`].
pub fn prune_threshold(voxel_size: f32) -> f32 {
    PRUNE_THRESHOLD_FRACTION * render_occupancy_threshold(voxel_size)
}

/// The stored bricks of `s` near density above [`prune_threshold`] (dilated by
/// [`PRUNE_DILATION`]), the rest the renderer's current empty feature.
pub fn prune_sparse(s: &SparseVolume, renderer: &Renderer<f32>, w: &Weights<f32>) -> SparseVolume {
    let sigma = row_densities(&s.view(), w);
    let thr = prune_threshold(s.voxel_size());
    // a contracted volume's shell is marched in longer steps: a lower density is visible there
    let contraction = s.space.contraction(s.scene_box);
    let view = s.view();
    let two_voxels = contraction.map(|c| 2.0 * (s.scene_box.size() / (s.res - 1) as f32 / c.half()).max_element()).unwrap_or(0.0);
    let mut hit = vec![false; s.index.len()];
    for slot in 1..s.slots() {
        hit[s.brick_of_slot[slot] as usize] = (0..BRICK3).any(|local| {
            let row = slot * BRICK3 + local;
            let Some(v) = s.vertex_of_row(row).filter(|p| p.iter().all(|&c| c < s.res)) else { return false };
            let scale = match &contraction {
                None => 1.0,
                Some(c) => c.step_scale(view.vertex_point(v), two_voxels),
            };
            sigma[row] * scale > thr
        });
    }
    let mut out = s.subset(&dilate_bricks(&hit, s.bricks_per_axis, PRUNE_DILATION));
    out.set_empty_feature(&empty_feature(renderer).feature);
    out
}

/// The sparse form of a dense `v`: [`prune_sparse`] of all its bricks.
pub fn prune(v: &DenseVolume, renderer: &Renderer<f32>, w: &Weights<f32>) -> SparseVolume {
    prune_sparse(&SparseVolume::full(v, &[0.0; FEATURES]), renderer, w)
}

/// Save `pruned` when it keeps at most [`SPARSE_MAX_KEPT`] of its bricks, else the dense grid
/// `dense()` gives.
fn save_sparse_or_dense<'a>(path: &Path, pruned: &SparseVolume, meta: &VolumeMeta, dense: impl FnOnce() -> Cow<'a, DenseVolume>) -> Result<VolumeStorage, VolumeFileError> {
    if pruned.kept_fraction() <= SPARSE_MAX_KEPT {
        save_sparse_volume(path, pruned, meta)?;
        return Ok(VolumeStorage::Sparse { kept: pruned.kept_fraction() });
    }
    save_volume(path, &dense(), meta)?;
    Ok(VolumeStorage::Dense)
}

/// Save `s` sparse when pruning keeps at most [`SPARSE_MAX_KEPT`] of its bricks, else dense.
pub fn save_volume_auto(path: &Path, s: &SparseVolume, meta: &VolumeMeta, renderer: &Renderer<f32>, w: &Weights<f32>) -> Result<VolumeStorage, VolumeFileError> {
    if s.channels != FEATURES {
        save_volume(path, &s.to_dense(), meta)?;
        return Ok(VolumeStorage::Dense);
    }
    save_sparse_or_dense(path, &prune_sparse(s, renderer, w), meta, || Cow::Owned(s.to_dense()))
}

/// [`save_volume_auto`] of a dense volume.
pub fn save_dense_volume_auto(path: &Path, v: &DenseVolume, meta: &VolumeMeta, renderer: &Renderer<f32>, w: &Weights<f32>) -> Result<VolumeStorage, VolumeFileError> {
    if v.channels != FEATURES {
        save_volume(path, v, meta)?;
        return Ok(VolumeStorage::Dense);
    }
    save_sparse_or_dense(path, &prune(v, renderer, w), meta, || Cow::Borrowed(v))
}
