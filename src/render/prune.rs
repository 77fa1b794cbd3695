//! Leaving out what a scene does not need on disk: a volume is saved sparse (only the bricks near
//! anything with density, see `volume::SparseVolume`) when that keeps at most
//! [`SPARSE_MAX_KEPT`] of its bricks, dense otherwise.

use super::load::RENDER_OCCUPANCY_ALPHA;
use crate::renderer::empty::empty_feature;
use crate::renderer::mlp::{densities, Weights};
use crate::renderer::{Renderer, FEATURES};
use crate::train::scene::occupancy_threshold;
use crate::volume::{occupied_bricks, save_sparse_volume, save_volume, DenseVolume, SparseVolume, VolumeFileError, VolumeMeta, VolumeStorage};
use rayon::prelude::*;
use std::path::Path;

/// Largest fraction of kept bricks at which a volume is stored sparse.
pub const SPARSE_MAX_KEPT: f64 = 0.5;
/// Bricks are kept around vertices denser than this fraction of the render occupancy threshold.
pub const PRUNE_THRESHOLD_FRACTION: f32 = 1.0;
/// Bricks kept around each occupied brick, per direction.
pub const PRUNE_DILATION: usize = 1;

/// The renderer's density at every vertex (dense vertex order).
pub fn vertex_densities(v: &DenseVolume, w: &Weights<f32>) -> Vec<f32> {
    let slab = v.res * v.res;
    (0..v.res)
        .into_par_iter()
        .flat_map_iter(|z| {
            let base = z * slab * FEATURES;
            let feats: Vec<[f32; FEATURES]> = v.data[base..base + slab * FEATURES].chunks_exact(FEATURES).map(|c| <[f32; FEATURES]>::try_from(c).expect("F values")).collect();
            densities(w, &feats)
        })
        .collect()
}

/// Density below which a vertex does not keep its brick: a tenth of the density at which half a
/// voxel step reaches alpha [`RENDER_OCCUPANCY_ALPHA`].
pub fn prune_threshold(v: &DenseVolume) -> f32 {
    PRUNE_THRESHOLD_FRACTION * occupancy_threshold(RENDER_OCCUPANCY_ALPHA, 0.5 * v.voxel_size())
}

/// The sparse form of `v`: bricks near density above [`prune_threshold`], the rest the renderer's
/// empty feature.
pub fn prune(v: &DenseVolume, renderer: &Renderer<f32>, w: &Weights<f32>) -> SparseVolume {
    let keep = occupied_bricks(v.res, &vertex_densities(v, w), prune_threshold(v), PRUNE_DILATION);
    SparseVolume::from_dense(v, &keep, &empty_feature(renderer).feature)
}

/// Save `v` sparse when that keeps at most [`SPARSE_MAX_KEPT`] of its bricks, else dense.
pub fn save_volume_auto(path: &Path, v: &DenseVolume, meta: &VolumeMeta, renderer: &Renderer<f32>, w: &Weights<f32>) -> Result<VolumeStorage, VolumeFileError> {
    if v.channels == FEATURES {
        let s = prune(v, renderer, w);
        if s.kept_fraction() <= SPARSE_MAX_KEPT {
            save_sparse_volume(path, &s, meta)?;
            return Ok(VolumeStorage::Sparse { kept: s.kept_fraction() });
        }
    }
    save_volume(path, v, meta)?;
    Ok(VolumeStorage::Dense)
}
