//! Validation of a deformation over a region before any work: the Jacobian sampled on a grid at
//! least as fine as the source's voxels.

use super::map::Map;
use crate::dataset::Aabb;
use glam::{DVec3, Vec3};
use rayon::prelude::*;

/// `det J` below this (and above 0) is degenerate: a volume element shrinks more than 100-fold, so
/// the resampled features of the region collapse into a fraction of a destination voxel.
pub const DET_FLOOR: f64 = 0.01;

/// Most samples one check takes (a 256^3 grid); a finer request samples at this count instead
/// (then the spacing is coarser than asked and the report says so).
pub const MAX_SAMPLES: usize = 256 * 256 * 256;

/// What sampling the Jacobian over a box found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JacobianSummary {
    pub samples: usize,
    /// Spacing of the sample grid (world units, largest over the axes).
    pub spacing: f32,
    /// The smallest orientation measure ([`Map::orientation`]) and where (undeformed point).
    pub min_det: f64,
    pub worst: Vec3,
    /// The largest `det J`.
    pub max_det: f64,
    /// Bounds of the deformed sample points.
    pub image: Aabb,
}

/// Grid points per axis covering `size` at `spacing` or finer (at least 2).
fn counts(b: Aabb, spacing: f32) -> [usize; 3] {
    let n = |s: f32| ((s / spacing).ceil() as usize + 1).max(2);
    let s = b.size();
    let mut c = [n(s.x), n(s.y), n(s.z)];
    let total = c[0] * c[1] * c[2];
    if total > MAX_SAMPLES {
        let f = (MAX_SAMPLES as f64 / total as f64).cbrt();
        c = c.map(|k| ((k as f64 * f) as usize).max(2));
    }
    c
}

/// Sample `map` over the grid of box `b` at `spacing` (or finer), keeping the points `keep` accepts.
pub fn sample_jacobian(map: &Map, b: Aabb, spacing: f32, keep: &(dyn Fn(Vec3) -> bool + Sync)) -> Option<JacobianSummary> {
    let c = counts(b, spacing);
    let step = (b.max - b.min) / Vec3::new((c[0] - 1) as f32, (c[1] - 1) as f32, (c[2] - 1) as f32);
    let point = |x: usize, y: usize, z: usize| b.min + step * Vec3::new(x as f32, y as f32, z as f32);
    struct Acc {
        n: usize,
        min: f64,
        worst: Vec3,
        max: f64,
        lo: DVec3,
        hi: DVec3,
    }
    let empty = || Acc { n: 0, min: f64::INFINITY, worst: Vec3::ZERO, max: f64::NEG_INFINITY, lo: DVec3::INFINITY, hi: DVec3::NEG_INFINITY };
    let acc = (0..c[2])
        .into_par_iter()
        .map(|z| {
            let mut a = empty();
            for y in 0..c[1] {
                for x in 0..c[0] {
                    let p = point(x, y, z);
                    if !keep(p) {
                        continue;
                    }
                    let pd = p.as_dvec3();
                    let det = map.orientation(pd);
                    let q = map.forward(pd);
                    a.n += 1;
                    // NaN counts as the worst
                    if !(det >= a.min) {
                        a.min = det;
                        a.worst = p;
                    }
                    a.max = a.max.max(det);
                    a.lo = a.lo.min(q);
                    a.hi = a.hi.max(q);
                }
            }
            a
        })
        .reduce(empty, |a, b| {
            let (min, worst) = if !(b.min >= a.min) { (b.min, b.worst) } else { (a.min, a.worst) };
            Acc { n: a.n + b.n, min, worst, max: a.max.max(b.max), lo: a.lo.min(b.lo), hi: a.hi.max(b.hi) }
        });
    (acc.n > 0).then(|| JacobianSummary {
        samples: acc.n,
        spacing: step.max_element(),
        min_det: acc.min,
        worst: acc.worst,
        max_det: acc.max,
        image: Aabb::new(acc.lo.as_vec3(), acc.hi.as_vec3()),
    })
}

/// The problem the summary shows, if any: folding (`det J <= 0`) or degenerate (`< DET_FLOOR`).
pub fn jacobian_problem(s: &JacobianSummary) -> Option<String> {
    let w = s.worst;
    let at = format!("at ({:.4}, {:.4}, {:.4}), the worst of {} samples {:.4} apart", w.x, w.y, w.z, s.samples, s.spacing);
    // NaN (a map that breaks down) counts as folding
    if !(s.min_det > 0.0) {
        Some(format!("the deformation folds: det J = {:.4} <= 0 {at}", s.min_det))
    } else if s.min_det < DET_FLOOR {
        Some(format!("the deformation degenerates: det J = {:.2e} below the floor {DET_FLOOR} {at}", s.min_det))
    } else {
        None
    }
}
