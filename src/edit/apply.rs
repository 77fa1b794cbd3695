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
use crate::deform::{InversionFailure, Map, NewtonStats, Solver};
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

/// The source's view frame at a world point (trilinear blend, normalised), `None` where it has none.
fn sample_frame(v: &DenseVolume, p: Vec3) -> Option<[f32; 4]> {
    v.frames.as_ref()?;
    let view = v.view();
    let g = v.grid_from_world(p);
    let q = view.frame_at(&view.corners(g.to_array()))?;
    Some(glam::Quat::from_array(q).normalize().to_array())
}

/// The frame a written vertex gets: the placement's turn, then the source's own frame.
fn written_frame(placed: Option<[f32; 4]>, source: Option<[f32; 4]>) -> Option<[f32; 4]> {
    match (placed, source) {
        (None, s) => s,
        (p, None) => p,
        (Some(p), Some(s)) => Some(crate::math::frame::compose_frames(s, p)),
    }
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
                if let Some(fr) = &mut v.frames {
                    fr[z * res * res + i] = crate::math::frame::IDENTITY_FRAME;
                }
                n += 1;
            }
        }
    }
    n
}

/// Where destination vertices come from: a similarity, or a deformation followed by one
/// ([`DeformedPlacement`]). `State` is per-thread solver state (Newton hints and statistics).
pub trait BackwardMap: Sync {
    type State: Send;
    fn new_state(&self) -> Self::State;
    /// Called at the start of each row of destination vertices.
    fn start_row(&self, _state: &mut Self::State) {}
    /// The source point of destination point `q` (`Ok(None)`: nothing maps there).
    fn source_of(&self, q: Vec3, state: &mut Self::State) -> Result<Option<Vec3>, InversionFailure>;
    /// A box holding the image of the source box `b`.
    fn image_bounds(&self, b: Aabb) -> Aabb;
    /// The Newton statistics a state gathered.
    fn newton_stats(&self, _state: &Self::State) -> NewtonStats {
        NewtonStats::default()
    }
    /// The view frame of the backward map at source point `p` ([`crate::math::frame`]: the rotation
    /// of its Jacobian); `None` where it turns nothing.
    fn frame_at(&self, p: Vec3) -> Option<[f32; 4]>;
}

impl BackwardMap for Similarity {
    type State = ();
    fn new_state(&self) {}
    #[inline]
    fn source_of(&self, q: Vec3, _: &mut ()) -> Result<Option<Vec3>, InversionFailure> {
        Ok(Some(self.apply_inverse(q)))
    }
    fn image_bounds(&self, b: Aabb) -> Aabb {
        self.apply_box(b)
    }
    /// The inverse rotation, everywhere.
    fn frame_at(&self, _p: Vec3) -> Option<[f32; 4]> {
        crate::math::frame::turning(crate::math::frame::frame_from_quat(self.rotation.inverse().normalize()))
    }
}

/// `p_dst = then(map(p_src))`: a deformation in the source's space, then a similarity. Backward:
/// `map^-1(then^-1(q))`, lattices by Newton to `tol` (world units: 1e-3 source voxels).
#[derive(Clone, Debug)]
pub struct DeformedPlacement {
    pub map: Map,
    pub then: Similarity,
    pub tol: f64,
    /// Spacing at which [`BackwardMap::image_bounds`] samples the region's boundary (a source voxel).
    pub spacing: f32,
}

/// Newton tolerance of backward solves, in source voxels.
pub const NEWTON_TOL_VOXELS: f64 = 1e-3;

impl DeformedPlacement {
    pub fn new(map: Map, then: Similarity, src: &DenseVolume) -> Self {
        let h = src.voxel_size();
        Self { map, then, tol: NEWTON_TOL_VOXELS * f64::from(h), spacing: h }
    }
}

impl BackwardMap for DeformedPlacement {
    type State = Solver;
    fn new_state(&self) -> Solver {
        Solver::new(self.tol)
    }
    fn start_row(&self, s: &mut Solver) {
        s.reset_hints();
    }
    fn newton_stats(&self, s: &Solver) -> NewtonStats {
        s.stats
    }
    fn source_of(&self, q: Vec3, s: &mut Solver) -> Result<Option<Vec3>, InversionFailure> {
        let x = self.then.apply_inverse(q).as_dvec3();
        Ok(self.map.backward(x, s)?.map(|p| p.as_vec3()))
    }
    /// The transpose of the rotation of the forward Jacobian `s Q J_D(p)` (the backward map's).
    fn frame_at(&self, p: Vec3) -> Option<[f32; 4]> {
        let j = glam::DMat3::from_quat(self.then.rotation.as_dquat()) * self.map.jacobian(p.as_dvec3());
        crate::math::frame::turning(crate::math::frame::frame_of(crate::math::frame::polar_rotation(j)?.transpose()))
    }
    /// The deformed boundary of `b` sampled at [`DeformedPlacement::spacing`] (a continuous one-to-one
    /// map takes a box's interior inside its boundary's image), grown by three samples, then placed.
    fn image_bounds(&self, b: Aabb) -> Aabb {
        let n = |s: f32| ((s / self.spacing).ceil() as usize + 1).max(2);
        let c = [n(b.size().x), n(b.size().y), n(b.size().z)];
        let at = |i: usize, k: usize| b.min[k] + b.size()[k] * i as f32 / (c[k] - 1) as f32;
        let (mut lo, mut hi) = (glam::DVec3::INFINITY, glam::DVec3::NEG_INFINITY);
        for face in 0..6 {
            let (k, side) = (face / 2, face % 2);
            let (k1, k2) = ((k + 1) % 3, (k + 2) % 3);
            for i in 0..c[k1] {
                for j in 0..c[k2] {
                    let mut p = Vec3::ZERO;
                    p[k] = if side == 0 { b.min[k] } else { b.max[k] };
                    p[k1] = at(i, k1);
                    p[k2] = at(j, k2);
                    let q = self.map.forward(p.as_dvec3());
                    lo = lo.min(q);
                    hi = hi.max(q);
                }
            }
        }
        let grow = glam::DVec3::splat(3.0 * f64::from(self.spacing));
        self.then.apply_box(Aabb::new((lo - grow).as_vec3(), (hi + grow).as_vec3()))
    }
}

/// What a deformed paste did: vertices written and the Newton statistics of its lattice solves.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PasteReport {
    pub vertices: usize,
    pub newton: NewtonStats,
}

/// A destination vertex whose backward solve did not converge.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PasteFailure {
    pub vertex: [usize; 3],
    pub at: Vec3,
    pub failure: InversionFailure,
}

impl std::fmt::Display for PasteFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [x, y, z] = self.vertex;
        write!(
            f,
            "the lattice inversion did not converge at destination vertex ({x}, {y}, {z}) = ({:.4}, {:.4}, {:.4}) after {} Newton iterations (last step {:.3e} world units); nothing was written",
            self.at.x, self.at.y, self.at.z, self.failure.iterations, self.failure.last_step
        )
    }
}

/// Place `region` of `src` into `dst` under `dst_from_src` with `blend`. Returns the number of
/// destination vertices written.
pub fn paste(dst: &mut DenseVolume, src: &DenseVolume, region: &Region, dst_from_src: &Similarity, blend: Blend, ctx: &EditContext) -> usize {
    paste_or_clear(dst, src, region, dst_from_src, blend, ctx, false).expect("a similarity always inverts").0
}

/// Place `region` of `src` into `dst` deformed by `placement`, with `blend`. A destination vertex
/// whose lattice inversion does not converge fails the paste (and `dst` is left unchanged).
pub fn paste_deformed(dst: &mut DenseVolume, src: &DenseVolume, region: &Region, placement: &DeformedPlacement, blend: Blend, ctx: &EditContext) -> Result<PasteReport, PasteFailure> {
    let (vertices, newton) = paste_or_clear(dst, src, region, placement, blend, ctx, false)?;
    Ok(PasteReport { vertices, newton })
}

/// Set to the empty feature exactly the destination vertices that `paste` with `Blend::Replace`
/// would write (those whose preimage lies in the region): what a `Replace` placement kept as an
/// instance clears beneath itself. Returns the number of vertices cleared.
pub fn clear_placed(dst: &mut DenseVolume, src: &DenseVolume, region: &Region, dst_from_src: &Similarity, ctx: &EditContext) -> usize {
    paste_or_clear(dst, src, region, dst_from_src, Blend::Replace, ctx, true).expect("a similarity always inverts").0
}

/// Per written vertex: its index in the slab, its feature and its view frame (`None`: identity).
type SlabWrites = Vec<(usize, [f32; FEATURES], Option<[f32; 4]>)>;
/// One z-slab's writes and its solver state, or the first vertex that failed to invert.
type SlabResult<S> = Result<(SlabWrites, Option<S>), PasteFailure>;

#[allow(clippy::too_many_arguments)]
fn paste_or_clear<M: BackwardMap>(dst: &mut DenseVolume, src: &DenseVolume, region: &Region, placement: &M, blend: Blend, ctx: &EditContext, write_empty: bool) -> Result<(usize, NewtonStats), PasteFailure> {
    let Some(src_bounds) = region.bounds(super::plan::edit_box(src)) else { return Ok((0, NewtonStats::default())) };
    let Some([(x0, x1), (y0, y1), (z0, z1)]) = vertex_range(dst, placement.image_bounds(src_bounds)) else { return Ok((0, NewtonStats::default())) };
    let need_src_density = region.needs_density() || blend != Blend::Replace;
    let res = dst.res;
    let slab = res * res * FEATURES;
    let eps = 1e-5 * src.scene_box.size().max_element();
    let grown = Aabb::new(src_bounds.min - eps, src_bounds.max + eps);
    let dst_ref = &*dst;
    // per z-slab: (vertex index in slab, new feature), or the first vertex that failed to invert
    let writes: Vec<SlabResult<M::State>> = (z0..=z1)
        .into_par_iter()
        .map(|z| {
            let mut state = placement.new_state();
            let mut idx = Vec::new();
            let mut pts = Vec::new();
            let mut feats = Vec::new();
            for y in y0..=y1 {
                placement.start_row(&mut state);
                for x in x0..=x1 {
                    let q = vertex_position(dst_ref, x, y, z);
                    let Some(p) = placement.source_of(q, &mut state).map_err(|failure| PasteFailure { vertex: [x, y, z], at: q, failure })? else { continue };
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
            let w = keep
                .iter()
                .enumerate()
                .filter(|&(k, &i)| match blend {
                    Blend::Replace => true,
                    Blend::Over => sig[i] > ctx.occupied_density || sig[i] > dst_sig[k],
                    Blend::Max => {
                        let d = feature_at(dst_ref, idx[i].1, idx[i].2, z);
                        sig[i] > dst_sig[k] || (sig[i] == dst_sig[k] && feats[i].iter().zip(&d).map(|(a, b)| a.total_cmp(b)).find(|o| o.is_ne()) == Some(std::cmp::Ordering::Greater))
                    }
                })
                .map(|(_, &i)| match write_empty {
                    true => (idx[i].0, ctx.empty, None),
                    false => (idx[i].0, feats[i], written_frame(placement.frame_at(pts[i]), sample_frame(src, pts[i]))),
                })
                .collect();
            Ok((w, Some(state)))
        })
        .collect();
    let mut slabs = Vec::with_capacity(writes.len());
    let mut states = Vec::new();
    for w in writes {
        let (w, st) = w?;
        slabs.push(w);
        states.extend(st);
    }
    let newton = states.iter().fold(NewtonStats::default(), |mut a, s| {
        a.merge(&placement.newton_stats(s));
        a
    });
    // a turned write gives the destination frames (the identity wherever nothing turned)
    if dst.frames.is_none() && slabs.iter().flatten().any(|w| w.2.is_some()) {
        dst.frames = Some(vec![crate::math::frame::IDENTITY_FRAME; res * res * res]);
    }
    let mut n = 0;
    for (k, w) in slabs.iter().enumerate() {
        let z = z0 + k;
        let s = &mut dst.data[z * slab..(z + 1) * slab];
        for (i, f, q) in w {
            s[i * FEATURES..(i + 1) * FEATURES].copy_from_slice(f);
            if let Some(fr) = &mut dst.frames {
                fr[z * res * res + i] = q.unwrap_or(crate::math::frame::IDENTITY_FRAME);
            }
            n += 1;
        }
    }
    Ok((n, newton))
}
