//! How far an extracted mesh lies from an exact surface: the symmetric Chamfer distance.
//!
//! - mesh → truth: `|d(v)|` at every mesh vertex `v`, `d` the exact signed distance of the truth;
//! - truth → mesh: from points on the true surface (grid points within one spacing of it, moved
//!   onto it by Newton steps `p ← p − d(p) ∇d(p)`, kept where `|d| < 1e-4` spacing) to the nearest
//!   point of the nearest triangle (a uniform grid of triangles, searched ring by ring);
//! - Chamfer = the mean of the two means; Hausdorff = the larger maximum.
//!
//! Truths: the objects of a `cnerf synth` scene (the union of their exact SDFs: exact outside the
//! objects, a bound inside where two overlap) or spheres (centre, radius).

use super::marching::Surface;
use crate::dataset::Aabb;
use crate::scene::load::PlacedObject;
use crate::scene::sdf::shape_sdf;
use glam::Vec3;
use rayon::prelude::*;
use std::collections::HashMap;

/// An exact surface as a signed distance (negative inside), world units.
pub enum Truth {
    Objects(Vec<PlacedObject>),
    Spheres(Vec<(Vec3, f32)>),
}

impl Truth {
    pub fn distance(&self, p: Vec3) -> f32 {
        self.piece_distances(p).fold(f32::INFINITY, f32::min)
    }

    /// The signed distance of `p` to each piece (object or sphere), in order.
    fn piece_distances(&self, p: Vec3) -> Box<dyn Iterator<Item = f32> + '_> {
        match self {
            Truth::Objects(objs) => Box::new(objs.iter().map(move |o| shape_sdf(&o.shape, o.to_object(p)) * o.world_from_object.scale)),
            Truth::Spheres(s) => Box::new(s.iter().map(move |(c, r)| (p - *c).length() - r)),
        }
    }

    /// Index of the piece nearest `p` (object or sphere) and its signed distance there.
    pub fn nearest_piece(&self, p: Vec3) -> (usize, f32) {
        self.piece_distances(p).enumerate().fold((0, f32::INFINITY), |best, (i, v)| if v < best.1 { (i, v) } else { best })
    }

    /// Names of the pieces [`Truth::nearest_piece`] indexes.
    pub fn piece_names(&self) -> Vec<String> {
        match self {
            Truth::Objects(objs) => objs.iter().map(|o| o.name.clone()).collect(),
            Truth::Spheres(s) => (0..s.len()).map(|i| format!("sphere {i}")).collect(),
        }
    }

    fn gradient(&self, p: Vec3, h: f32) -> Vec3 {
        let d = |q: Vec3| self.distance(q);
        Vec3::new(d(p + Vec3::X * h) - d(p - Vec3::X * h), d(p + Vec3::Y * h) - d(p - Vec3::Y * h), d(p + Vec3::Z * h) - d(p - Vec3::Z * h)) / (2.0 * h)
    }

    /// Points on the surface inside `within`, about one per `spacing`² of area (module docs).
    pub fn surface_samples(&self, within: Aabb, spacing: f32) -> Vec<Vec3> {
        let n = (within.size() / spacing).ceil().to_array().map(|v| v as usize + 1);
        (0..n[2])
            .into_par_iter()
            .flat_map_iter(|z| {
                let mut out = vec![];
                for y in 0..n[1] {
                    for x in 0..n[0] {
                        let mut p = within.min + Vec3::new(x as f32, y as f32, z as f32) * spacing;
                        if self.distance(p).abs() > spacing {
                            continue;
                        }
                        for _ in 0..8 {
                            let g = self.gradient(p, 1e-3 * spacing).normalize_or_zero();
                            p -= self.distance(p) * g;
                        }
                        if self.distance(p).abs() < 1e-4 * spacing && within.contains(p) {
                            out.push(p);
                        }
                    }
                }
                out
            })
            .collect()
    }
}

/// Closest point of triangle `abc` to `p` (Ericson, Real-Time Collision Detection 5.1.5).
pub fn closest_on_triangle(p: Vec3, a: Vec3, b: Vec3, c: Vec3) -> Vec3 {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

/// Distance from each point to the nearest triangle of `s` (`+inf` for an empty mesh).
pub fn point_to_mesh(points: &[Vec3], s: &Surface, cell: f32) -> Vec<f32> {
    if s.triangles.is_empty() {
        return vec![f32::INFINITY; points.len()];
    }
    let key = |p: Vec3| (p / cell).floor().as_ivec3();
    let mut grid: HashMap<glam::IVec3, Vec<u32>> = HashMap::new();
    for (i, t) in s.triangles.iter().enumerate() {
        let [a, b, c] = t.map(|k| s.positions[k as usize]);
        let (lo, hi) = (key(a.min(b).min(c)), key(a.max(b).max(c)));
        for z in lo.z..=hi.z {
            for y in lo.y..=hi.y {
                for x in lo.x..=hi.x {
                    grid.entry(glam::IVec3::new(x, y, z)).or_default().push(i as u32);
                }
            }
        }
    }
    let (lo, hi) = grid.keys().fold((glam::IVec3::MAX, glam::IVec3::MIN), |(a, b), k| (a.min(*k), b.max(*k)));
    let max_ring = (hi - lo).max_element() + 2;
    points
        .par_iter()
        .map(|&p| {
            let k = key(p);
            let mut best = f32::INFINITY;
            for ring in 0..=max_ring {
                // every cell at Chebyshev distance `ring`; a hit closer than `ring * cell` cannot be beaten
                for z in -ring..=ring {
                    for y in -ring..=ring {
                        for x in -ring..=ring {
                            if x.abs().max(y.abs()).max(z.abs()) != ring {
                                continue;
                            }
                            if let Some(ts) = grid.get(&(k + glam::IVec3::new(x, y, z))) {
                                for &t in ts {
                                    let [a, b, c] = s.triangles[t as usize].map(|i| s.positions[i as usize]);
                                    best = best.min((closest_on_triangle(p, a, b, c) - p).length());
                                }
                            }
                        }
                    }
                }
                if best <= ring as f32 * cell {
                    break;
                }
            }
            best
        })
        .collect()
}

/// The Chamfer figures, world units.
#[derive(Clone, Debug, PartialEq)]
pub struct Chamfer {
    pub mesh_to_truth_mean: f32,
    /// Median of `|d(v)|` over the mesh vertices: the typical vertex, without the far outliers
    /// (floaters, unseen walls) that dominate a mean.
    pub mesh_to_truth_median: f32,
    /// Mean of the signed `d(v)`: positive when the mesh lies outside the true surface on average
    /// (a level in the density's outer fringe), negative inside.
    pub mesh_to_truth_signed_mean: f32,
    pub truth_to_mesh_mean: f32,
    /// `(mesh_to_truth_mean + truth_to_mesh_mean) / 2`.
    pub mean: f32,
    pub hausdorff: f32,
    pub vertices: usize,
    pub truth_points: usize,
}

/// Mesh → truth per piece of the truth: each vertex counted with its nearest object (or sphere).
#[derive(Clone, Debug, PartialEq)]
pub struct PieceDistance {
    pub name: String,
    pub vertices: usize,
    /// Mean `|d(v)|`, world units.
    pub mean: f32,
    /// Mean signed `d(v)` (positive: outside), world units.
    pub signed_mean: f32,
}

/// [`PieceDistance`] for every piece of `truth` that some vertex of `s` is nearest to.
pub fn per_piece(s: &Surface, truth: &Truth) -> Vec<PieceDistance> {
    let names = truth.piece_names();
    let near: Vec<(usize, f32)> = s.positions.par_iter().map(|p| truth.nearest_piece(*p)).collect();
    let mut acc = vec![(0usize, 0.0f64, 0.0f64); names.len()];
    for (i, d) in near {
        acc[i].0 += 1;
        acc[i].1 += d.abs() as f64;
        acc[i].2 += d as f64;
    }
    names
        .into_iter()
        .zip(acc)
        .filter(|(_, a)| a.0 > 0)
        .map(|(name, (n, abs, signed))| PieceDistance { name, vertices: n, mean: (abs / n as f64) as f32, signed_mean: (signed / n as f64) as f32 })
        .collect()
}

/// Chamfer distance between `s` and `truth` inside `within` (truth samples every `spacing`).
pub fn chamfer(s: &Surface, truth: &Truth, within: Aabb, spacing: f32) -> Chamfer {
    chamfer_where(s, truth, within, spacing, |_| true)
}

/// [`chamfer`] against the part of the truth's surface that `keep` accepts (e.g. what cameras
/// saw); the mesh side is unchanged.
pub fn chamfer_where(s: &Surface, truth: &Truth, within: Aabb, spacing: f32, keep: impl Fn(Vec3) -> bool + Sync) -> Chamfer {
    let signed: Vec<f32> = s.positions.par_iter().map(|p| truth.distance(*p)).collect();
    let m2t: Vec<f32> = signed.iter().map(|d| d.abs()).collect();
    let samples: Vec<Vec3> = truth.surface_samples(within, spacing).into_par_iter().filter(|&p| keep(p)).collect();
    let t2m = point_to_mesh(&samples, s, 2.0 * spacing);
    let mean = |v: &[f32]| if v.is_empty() { f32::NAN } else { (v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64) as f32 };
    let max = |v: &[f32]| v.iter().copied().fold(0.0, f32::max);
    let (a, b) = (mean(&m2t), mean(&t2m));
    let median = {
        let mut v = m2t.clone();
        v.sort_unstable_by(f32::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f32::NAN)
    };
    Chamfer { mesh_to_truth_mean: a, mesh_to_truth_median: median, mesh_to_truth_signed_mean: mean(&signed), truth_to_mesh_mean: b, mean: 0.5 * (a + b), hausdorff: max(&m2t).max(max(&t2m)), vertices: m2t.len(), truth_points: t2m.len() }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::marching::{marching_cubes, ScalarGrid};

    #[test]
    fn closest_point_regions() {
        let (a, b, c) = (Vec3::ZERO, Vec3::X, Vec3::Y);
        assert!((closest_on_triangle(Vec3::new(0.2, 0.2, 1.0), a, b, c) - Vec3::new(0.2, 0.2, 0.0)).length() < 1e-6);
        assert_eq!(closest_on_triangle(Vec3::new(-1.0, -1.0, 0.0), a, b, c), a);
        assert_eq!(closest_on_triangle(Vec3::new(0.5, -1.0, 0.0), a, b, c), Vec3::new(0.5, 0.0, 0.0));
        let q = closest_on_triangle(Vec3::new(1.0, 1.0, 0.0), a, b, c);
        assert!((q - Vec3::new(0.5, 0.5, 0.0)).length() < 1e-6);
    }

    #[test]
    fn a_shifted_sphere_measures_its_shift() {
        // the mesh of a sphere of radius 0.5 against the truth of radius 0.5 + e: Chamfer ~ e
        let n = 41;
        let mut g = ScalarGrid { n: [n; 3], origin: Vec3::splat(-1.0), spacing: Vec3::splat(0.05), values: vec![0.0; n * n * n] };
        for z in 0..n {
            for y in 0..n {
                for x in 0..n {
                    let i = g.index(x, y, z);
                    g.values[i] = 0.5 - g.point(x, y, z).length();
                }
            }
        }
        let s = marching_cubes(&g, 0.0);
        let e = 0.02;
        let c = chamfer(&s, &Truth::Spheres(vec![(Vec3::ZERO, 0.5 + e)]), Aabb::cube(1.0), 0.05);
        assert!(c.truth_points > 500 && c.vertices > 500);
        assert!((c.mesh_to_truth_mean - e).abs() < 0.003 && (c.truth_to_mesh_mean - e).abs() < 0.003, "{c:?}");
        assert!(c.hausdorff < e + 0.005);
        // two spheres: each vertex is counted with the nearer one
        let two = Truth::Spheres(vec![(Vec3::ZERO, 0.5 + e), (Vec3::new(3.0, 0.0, 0.0), 0.1)]);
        let pieces = per_piece(&s, &two);
        assert_eq!(pieces.len(), 1, "no vertex is near the far sphere: {pieces:?}");
        assert_eq!((pieces[0].name.as_str(), pieces[0].vertices), ("sphere 0", c.vertices));
        assert!((pieces[0].signed_mean + e).abs() < 0.003 && (pieces[0].mean - e).abs() < 0.003);
        // the mesh lies inside the larger truth: signed mean about -e, median about e
        assert!((c.mesh_to_truth_signed_mean + e).abs() < 0.003 && (c.mesh_to_truth_median - e).abs() < 0.003, "{c:?}");
    }
}
