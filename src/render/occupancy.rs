//! The occupancy grid's refresh from a volume's density (shared by training and rendering): one
//! jittered density sample per cell, folded into the grid's running maximum and thresholded.

use crate::renderer::mlp::Weights;
use crate::renderer::{MlpBatch, FEATURES};
use crate::volume::{FeatureField, GridView, Occupancy};
use glam::Vec3;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

/// Occupancy cells for a volume resolution: one cell per voxel, at most `max` per axis.
pub fn occupancy_cells(res: usize, max: usize) -> usize {
    (res - 1).clamp(1, max.max(1))
}

thread_local! {
    /// Per thread: the density batch, and which of the chunk's cells it holds.
    static OCC_WORK: std::cell::RefCell<(MlpBatch<f32>, Vec<u32>)> = std::cell::RefCell::new(Default::default());
}

/// Cells whose corner rows the refresh prefetches ahead of its gather.
const OCC_PREFETCH_AHEAD: usize = 4;

/// Density at one jittered point per cell, folded into the occupancy grid `passes` times.
pub fn refresh_occupancy(occ: &mut Occupancy, volume: &GridView<'_, f32>, weights: &Weights<f32>, decay: f32, threshold: f32, passes: usize, seed: u64) {
    refresh_occupancy_strided(occ, volume, weights, decay, threshold, passes, 1, 0, seed);
}

/// [`refresh_occupancy`] over the cells `phase, phase + stride, ...` only.
#[allow(clippy::too_many_arguments)]
pub fn refresh_occupancy_strided(occ: &mut Occupancy, volume: &GridView<'_, f32>, weights: &Weights<f32>, decay: f32, threshold: f32, passes: usize, stride: usize, phase: usize, seed: u64) {
    refresh_field_strided(occ, volume, volume, weights, decay, threshold, passes, stride, phase, seed);
}

/// [`refresh_occupancy_strided`] of any encoding `field`, marched on the grid geometry `volume`
/// (its resolution, box and space; its values only for the empty feature of absent bricks).
#[allow(clippy::too_many_arguments)]
pub fn refresh_field_strided<E: FeatureField<f32>>(occ: &mut Occupancy, volume: &GridView<'_, f32>, field: &E, weights: &Weights<f32>, decay: f32, threshold: f32, passes: usize, stride: usize, phase: usize, seed: u64) {
    let cells = occ.strided_count(stride, phase);
    // cells whose point reads only absent bricks see the empty feature: one density for them all
    // (slot 0 of a brick layout holds the empty feature at every vertex)
    let sigma_empty = match volume.bricks {
        Some(_) => crate::renderer::mlp::densities(weights, &[std::array::from_fn(|c| volume.data[c])])[0],
        None => 0.0,
    };
    for pass in 0..passes {
        let chunk = 4096;
        let occ_ref = &*occ;
        let sigma: Vec<f32> = (0..cells.div_ceil(chunk))
            .into_par_iter()
            .map(|c| OCC_WORK.with_borrow_mut(|(m, at)| {
                let mut rng = rand_pcg::Pcg64::seed_from_u64(seed ^ ((pass as u64) << 40) ^ (c as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
                let (a, b) = (c * chunk, ((c + 1) * chunk).min(cells));
                m.feat.clear();
                at.clear();
                // the lookups first, then the gathers with the rows of a few cells ahead prefetched
                // (the cells are scattered over the volume: the gathers otherwise wait on each row)
                let mut lookups = Vec::with_capacity(b - a);
                for i in a..b {
                    let jitter = Vec3::new(rng.random(), rng.random(), rng.random());
                    let g = volume.grid_from_world(occ_ref.cell_point(phase + i * stride, jitter));
                    let cn = field.lookup([g.x, g.y, g.z]);
                    if !field.all_empty(&cn) {
                        at.push((i - a) as u32);
                        lookups.push(cn);
                    }
                }
                for cn in lookups.iter().take(OCC_PREFETCH_AHEAD) {
                    field.prefetch(cn);
                }
                for (k, cn) in lookups.iter().enumerate() {
                    if let Some(ahead) = lookups.get(k + OCC_PREFETCH_AHEAD) {
                        field.prefetch(ahead);
                    }
                    m.feat.push(field.gather::<FEATURES>(cn));
                }
                m.density_forward(weights);
                let mut out = vec![sigma_empty; b - a];
                for (&j, &s) in at.iter().zip(&m.sigma) {
                    out[j as usize] = s;
                }
                out
            }))
            .flatten()
            .collect();
        let sigma = scale_for_space(sigma, occ, volume, stride, phase);
        occ.update_strided(&sigma, stride, phase, if pass == 0 { decay } else { 1.0 }, threshold);
    }
}

/// The densities of cells `phase, phase + stride, ...` as the occupancy threshold (set for the
/// step `dt`) must see them: unchanged for a bounded volume; in a contracted one, times how much
/// longer than `dt` a march step there may be ([`shell_step_scales`]).
pub fn scale_for_space(sigma: Vec<f32>, occ: &Occupancy, volume: &GridView<'_, f32>, stride: usize, phase: usize) -> Vec<f32> {
    match volume.space.contraction(volume.scene_box) {
        None => sigma,
        Some(c) => {
            let scale = shell_step_scales(occ, &c, stride, phase);
            sigma.iter().zip(scale).map(|(s, k)| s * k).collect()
        }
    }
}

/// Per cell `phase, phase + stride, ...` of a contracted grid: how much longer than `dt` a march
/// step there may be ([`crate::math::contract::Contraction::step_scale`] at the cell centre, the
/// outermost layer of cells holding the sky samples), so that the density threshold (set for `dt`)
/// sees the opacity of the longest step.
fn shell_step_scales(occ: &Occupancy, c: &crate::math::contract::Contraction, stride: usize, phase: usize) -> Vec<f32> {
    let cell_n = (occ.scene_box.size() / occ.cells as f32 / c.half()).max_element();
    (0..occ.strided_count(stride, phase)).map(|i| c.step_scale(occ.cell_point(phase + i * stride, Vec3::splat(0.5)), cell_n)).collect()
}

/// The jittered grid-unit points [`refresh_occupancy_strided`] evaluates in pass `pass` (same
/// generator and order), for backends that evaluate the density elsewhere.
pub fn occupancy_points(occ: &Occupancy, volume: &GridView<'_, f32>, pass: usize, stride: usize, phase: usize, seed: u64) -> Vec<[f32; 3]> {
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

/// The step, in voxels, over which occupancy alphas are measured, in training and in rendering
/// alike, whatever step either marches with: a cell is occupied where the density reaches
/// `occupancy_threshold(alpha, OCCUPANCY_STEP_PER_VOXEL * voxel)`. Training's threshold used to
/// follow its own step, so a run trained at `step_per_voxel: 1.0` kept density at half the render
/// occupancy's threshold, which the render then skipped (cornell: 32.8 dB rendered against 37.6 dB
/// in training, session 16).
pub const OCCUPANCY_STEP_PER_VOXEL: f32 = 0.5;

/// The density threshold of an occupancy alpha `alpha` in a grid of voxel size `voxel` (world
/// units): alpha over [`OCCUPANCY_STEP_PER_VOXEL`] voxels.
pub fn occupancy_density_threshold(alpha: f32, voxel: f32) -> f32 {
    occupancy_threshold(alpha, OCCUPANCY_STEP_PER_VOXEL * voxel)
}
