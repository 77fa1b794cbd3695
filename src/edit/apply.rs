//! Applying operations to dense volumes. Everything is **destination driven**: each vertex of the
//! volume being written asks where it comes from (`p_src = placement^-1(p_dst)`) and reads the source
//! trilinearly there, so rotations and scales leave no holes.
//!
//! Blend modes decide, per destination vertex whose preimage lies in the region:
//! `Replace` takes the source feature; `Over` takes it where the source is occupied
//! (`sigma_src > occupied_density`) and, elsewhere, where it is denser than the destination (so an
//! object's soft surface shell comes along into empty space); `Max` takes the denser of source and
//! destination (ties broken by comparing the features, so `Max` is commutative).

use super::region::Region;
use super::transform::Similarity;
use crate::dataset::Aabb;
use crate::renderer::mlp::Weights;
use crate::render::prune::vertex_densities;
use crate::renderer::mlp::densities;
use crate::renderer::FEATURES;
use crate::volume::{vertex_index, DenseVolume};
use glam::Vec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How placed source features combine with the destination.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Blend {
    /// The source replaces the destination everywhere in the placed region.
    Replace,
    /// The source wins where it is occupied (`sigma > occupied_density`); elsewhere the denser wins.
    #[default]
    Over,
    /// The denser of source and destination wins.
    Max,
}

/// What every operation needs besides the volumes.
#[derive(Clone, Copy, Debug)]
pub struct EditContext<'a> {
    pub weights: &'a Weights<f32>,
    /// The renderer's canonical empty feature.
    pub empty: [f32; FEATURES],
    /// Density above which a feature counts as occupied (`Over`).
    pub occupied_density: f32,
}

/// Grid coordinates closer than this (in voxels) to a vertex snap onto it, so identity and
/// whole-voxel placements copy features exactly.
const SNAP: f32 = 1e-3;

/// World position of vertex `(x, y, z)`.
#[inline]
pub fn vertex_position(v: &DenseVolume, x: usize, y: usize, z: usize) -> Vec3 {
    v.view().vertex_point([x, y, z])
}

fn feature_at(v: &DenseVolume, x: usize, y: usize, z: usize) -> [f32; FEATURES] {
    let i = vertex_index(v.res, FEATURES, x, y, z, 0);
    v.data[i..i + FEATURES].try_into().expect("F values")
}

/// Trilinear source feature at a world point (snapped to a vertex when within [`SNAP`]).
fn sample(v: &DenseVolume, p: Vec3) -> [f32; FEATURES] {
    let mut g = v.grid_from_world(p);
    let r = g.round();
    let snap = (g - r).abs().cmplt(Vec3::splat(SNAP));
    g = Vec3::select(snap, r, g);
    v.view().gather_fixed::<FEATURES>(g.to_array())
}

/// Inclusive vertex index range per axis covering world box `b` (clamped to the grid), or `None`.
fn vertex_range(v: &DenseVolume, b: Aabb) -> Option<[(usize, usize); 3]> {
    let lo = v.grid_from_world(b.min);
    let hi = v.grid_from_world(b.max);
    let m = (v.res - 1) as f32;
    let mut out = [(0, 0); 3];
    for k in 0..3 {
        let (a, c) = ((lo[k] - SNAP).ceil().max(0.0), (hi[k] + SNAP).floor().min(m));
        if a > c {
            return None;
        }
        out[k] = (a as usize, c as usize);
    }
    Some(out)
}

/// Set every vertex of `v` inside (`inside = true`) or outside the region to the empty feature.
/// Only vertices in the edit box ([`super::plan::edit_box`]) change: a contracted volume keeps its
/// shell (what lies beyond the box) under `Remove` and `Crop` alike. Returns the number of vertices
/// cleared.
pub fn clear(v: &mut DenseVolume, region: &Region, inside: bool, ctx: &EditContext) -> usize {
    let res = v.res;
    let slab = res * res * FEATURES;
    let sig = if region.needs_density() { vertex_densities(v, ctx.weights) } else { vec![0.0; res * res * res] };
    let snapshot = &*v;
    let edit = super::plan::edit_box(v);
    let tol = Vec3::splat(1e-4 * v.voxel_size());
    let in_edit = |p: Vec3| p.cmpge(edit.min - tol).all() && p.cmple(edit.max + tol).all();
    let masks: Vec<Vec<bool>> = (0..res)
        .into_par_iter()
        .map(|z| {
            let sig = &sig[z * res * res..(z + 1) * res * res];
            (0..res * res)
                .map(|i| {
                    let p = vertex_position(snapshot, i % res, i / res, z);
                    in_edit(p) && region.contains(p, sig[i]) == inside
                })
                .collect()
        })
        .collect();
    let mut n = 0;
    for (z, mask) in masks.iter().enumerate() {
        let s = &mut v.data[z * slab..(z + 1) * slab];
        for (i, &m) in mask.iter().enumerate() {
            if m {
                s[i * FEATURES..(i + 1) * FEATURES].copy_from_slice(&ctx.empty);
                n += 1;
            }
        }
    }
    n
}

/// Place `region` of `src` into `dst` under `dst_from_src` with `blend`. Returns the number of
/// destination vertices written.
pub fn paste(dst: &mut DenseVolume, src: &DenseVolume, region: &Region, dst_from_src: &Similarity, blend: Blend, ctx: &EditContext) -> usize {
    paste_or_clear(dst, src, region, dst_from_src, blend, ctx, false)
}

/// Set to the empty feature exactly the destination vertices that `paste` with `Blend::Replace`
/// would write (those whose preimage lies in the region): what a `Replace` placement kept as an
/// instance clears beneath itself. Returns the number of vertices cleared.
pub fn clear_placed(dst: &mut DenseVolume, src: &DenseVolume, region: &Region, dst_from_src: &Similarity, ctx: &EditContext) -> usize {
    paste_or_clear(dst, src, region, dst_from_src, Blend::Replace, ctx, true)
}

#[allow(clippy::too_many_arguments)]
fn paste_or_clear(dst: &mut DenseVolume, src: &DenseVolume, region: &Region, dst_from_src: &Similarity, blend: Blend, ctx: &EditContext, write_empty: bool) -> usize {
    let Some(src_bounds) = region.bounds(super::plan::edit_box(src)) else { return 0 };
    let Some([(x0, x1), (y0, y1), (z0, z1)]) = vertex_range(dst, dst_from_src.apply_box(src_bounds)) else { return 0 };
    let need_src_density = region.needs_density() || blend != Blend::Replace;
    let res = dst.res;
    let slab = res * res * FEATURES;
    let eps = 1e-5 * src.scene_box.size().max_element();
    let grown = Aabb::new(src_bounds.min - eps, src_bounds.max + eps);
    let dst_ref = &*dst;
    // per z-slab: (vertex index in slab, new feature)
    let writes: Vec<Vec<(usize, [f32; FEATURES])>> = (z0..=z1)
        .into_par_iter()
        .map(|z| {
            let mut idx = Vec::new();
            let mut pts = Vec::new();
            let mut feats = Vec::new();
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let p = dst_from_src.apply_inverse(vertex_position(dst_ref, x, y, z));
                    if grown.contains(p) {
                        idx.push((y * res + x, x, y));
                        pts.push(p);
                        feats.push(sample(src, p));
                    }
                }
            }
            let sig = if need_src_density { densities(ctx.weights, &feats) } else { vec![0.0; feats.len()] };
            let keep: Vec<usize> = (0..pts.len()).filter(|&i| region.contains(pts[i], sig[i])).collect();
            let dst_sig = if blend != Blend::Replace {
                let f: Vec<[f32; FEATURES]> = keep.iter().map(|&i| feature_at(dst_ref, idx[i].1, idx[i].2, z)).collect();
                densities(ctx.weights, &f)
            } else {
                vec![]
            };
            keep.iter()
                .enumerate()
                .filter(|&(k, &i)| match blend {
                    Blend::Replace => true,
                    Blend::Over => sig[i] > ctx.occupied_density || sig[i] > dst_sig[k],
                    Blend::Max => {
                        let d = feature_at(dst_ref, idx[i].1, idx[i].2, z);
                        sig[i] > dst_sig[k] || (sig[i] == dst_sig[k] && feats[i].iter().zip(&d).map(|(a, b)| a.total_cmp(b)).find(|o| o.is_ne()) == Some(std::cmp::Ordering::Greater))
                    }
                })
                .map(|(_, &i)| (idx[i].0, if write_empty { ctx.empty } else { feats[i] }))
                .collect()
        })
        .collect();
    let mut n = 0;
    for (k, w) in writes.iter().enumerate() {
        let z = z0 + k;
        let s = &mut dst.data[z * slab..(z + 1) * slab];
        for (i, f) in w {
            s[i * FEATURES..(i + 1) * FEATURES].copy_from_slice(f);
            n += 1;
        }
    }
    n
}
