//! Regions of edit operations, in the world space of the volume they are evaluated on.
//!
//! A region is tested per point; `Density` reads the density the renderer gives the volume's
//! feature at that point, so a region can follow the objects themselves
//! (`Intersection([Box(..), Density(above: 5.0)])`).

use super::transform::{Rotation, Similarity};
use crate::dataset::Aabb;
use glam::Vec3;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Region {
    /// The whole volume.
    All,
    /// Axis-aligned box.
    Box { min: [f32; 3], max: [f32; 3] },
    /// A box of `half_extents` about `center`, rotated about its centre.
    OrientedBox { center: [f32; 3], half_extents: [f32; 3], rotate: Rotation },
    Sphere { center: [f32; 3], radius: f32 },
    /// Where the renderer's density of the volume's feature exceeds `above` (per world unit).
    Density { above: f32 },
    Union(Vec<Region>),
    Intersection(Vec<Region>),
    /// Points in the first region and not in the second.
    Difference(Box<Region>, Box<Region>),
    /// Points `p` whose image `placement(p)` lies in `region` (internal, not in the edit
    /// language: a copy of an instance keeps it clipped to the copied region, in the instance's
    /// own source coordinates). `region` must not read the density.
    #[serde(skip)]
    Placed { region: Box<Region>, placement: Similarity },
}

fn aabb_union(a: Option<Aabb>, b: Option<Aabb>) -> Option<Aabb> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.union(&b)),
        (a, None) => a,
        (None, b) => b,
    }
}

fn aabb_intersection(a: Option<Aabb>, b: Option<Aabb>) -> Option<Aabb> {
    let (a, b) = (a?, b?);
    let (lo, hi) = (a.min.max(b.min), a.max.min(b.max));
    lo.cmple(hi).all().then(|| Aabb::new(lo, hi))
}

impl Region {
    /// Whether `p` lies in the region; `density` is the volume's density at `p` (only read by
    /// `Density`, see [`Region::needs_density`]).
    pub fn contains(&self, p: Vec3, density: f32) -> bool {
        match self {
            Region::All => true,
            Region::Box { min, max } => p.cmpge(Vec3::from(*min)).all() && p.cmple(Vec3::from(*max)).all(),
            Region::OrientedBox { center, half_extents, rotate } => {
                let local = rotate.quat().inverse() * (p - Vec3::from(*center));
                local.abs().cmple(Vec3::from(*half_extents)).all()
            }
            Region::Sphere { center, radius } => (p - Vec3::from(*center)).length_squared() <= radius * radius,
            Region::Density { above } => density > *above,
            Region::Union(rs) => rs.iter().any(|r| r.contains(p, density)),
            Region::Intersection(rs) => rs.iter().all(|r| r.contains(p, density)),
            Region::Difference(a, b) => a.contains(p, density) && !b.contains(p, density),
            Region::Placed { region, placement } => region.contains(placement.apply(p), density),
        }
    }

    /// Whether [`Region::contains`] reads the density.
    pub fn needs_density(&self) -> bool {
        match self {
            Region::Density { .. } => true,
            Region::Union(rs) | Region::Intersection(rs) => rs.iter().any(Region::needs_density),
            Region::Difference(a, b) => a.needs_density() || b.needs_density(),
            Region::Placed { region, .. } => region.needs_density(),
            _ => false,
        }
    }

    /// A box that holds every point of the region inside `volume_box` (`None`: provably empty).
    pub fn bounds(&self, volume_box: Aabb) -> Option<Aabb> {
        let b = match self {
            Region::All | Region::Density { .. } => Some(volume_box),
            Region::Box { min, max } => Some(Aabb::new(Vec3::from(*min), Vec3::from(*max))),
            Region::OrientedBox { center, half_extents, rotate } => {
                let q = rotate.quat();
                let h = Vec3::from(*half_extents);
                let ext = (q * Vec3::X * h.x).abs() + (q * Vec3::Y * h.y).abs() + (q * Vec3::Z * h.z).abs();
                Some(Aabb::new(Vec3::from(*center) - ext, Vec3::from(*center) + ext))
            }
            Region::Sphere { center, radius } => Some(Aabb::new(Vec3::from(*center) - *radius, Vec3::from(*center) + *radius)),
            Region::Union(rs) => rs.iter().fold(None, |acc, r| aabb_union(acc, r.bounds(volume_box))),
            Region::Intersection(rs) => rs.iter().try_fold(volume_box, |acc, r| aabb_intersection(Some(acc), r.bounds(volume_box))),
            Region::Difference(a, _) => a.bounds(volume_box),
            // the region's bounds within the image of the box, mapped back
            Region::Placed { region, placement } => region.bounds(placement.apply_box(volume_box)).map(|b| placement.inverse().apply_box(b)),
        };
        aabb_intersection(b, Some(volume_box))
    }

    /// Problems with the region's numbers, each prefixed with `at` (the field path).
    pub fn problems(&self, at: &str, out: &mut Vec<String>) {
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        match self {
            Region::All => {}
            Region::Box { min, max } => {
                if !finite(min) || !finite(max) || !(0..3).all(|k| min[k] < max[k]) {
                    out.push(format!("{at}: Box needs finite min < max on every axis, got min {min:?} max {max:?}"));
                }
            }
            Region::OrientedBox { center, half_extents, rotate } => {
                if !finite(center) || !finite(half_extents) || half_extents.iter().any(|&h| h <= 0.0) {
                    out.push(format!("{at}: OrientedBox needs a finite centre and positive half_extents, got {half_extents:?}"));
                }
                if let Some(p) = rotate.problem() {
                    out.push(format!("{at}: OrientedBox {p}"));
                }
            }
            Region::Sphere { center, radius } => {
                if !(finite(center) && radius.is_finite() && *radius > 0.0) {
                    out.push(format!("{at}: Sphere needs a finite centre and a positive radius, got radius {radius}"));
                }
            }
            Region::Density { above } => {
                if !(above.is_finite() && *above > 0.0) {
                    out.push(format!("{at}: Density needs a positive finite threshold, got above: {above}"));
                }
            }
            Region::Union(rs) | Region::Intersection(rs) => {
                if rs.is_empty() {
                    out.push(format!("{at}: an empty list (Union([]) is nothing, Intersection([]) is ambiguous): list at least one region"));
                }
                for (i, r) in rs.iter().enumerate() {
                    r.problems(&format!("{at}[{i}]"), out);
                }
            }
            Region::Difference(a, b) => {
                a.problems(&format!("{at}.0"), out);
                b.problems(&format!("{at}.1"), out);
            }
            Region::Placed { region, .. } => region.problems(at, out),
        }
    }

    /// The smallest density threshold among `Density` parts (for the idempotence check of removal).
    pub fn min_density_threshold(&self) -> Option<f32> {
        match self {
            Region::Density { above } => Some(*above),
            Region::Union(rs) | Region::Intersection(rs) => rs.iter().filter_map(Region::min_density_threshold).reduce(f32::min),
            Region::Difference(a, b) => [a.min_density_threshold(), b.min_density_threshold()].into_iter().flatten().reduce(f32::min),
            Region::Placed { region, .. } => region.min_density_threshold(),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_and_combinations() {
        let b = Region::Box { min: [-1.0; 3], max: [0.0; 3] };
        let s = Region::Sphere { center: [0.0; 3], radius: 0.5 };
        let o = Region::OrientedBox { center: [0.0; 3], half_extents: [1.0, 0.1, 0.1], rotate: Rotation { axis: [0.0, 0.0, 1.0], degrees: 90.0 } };
        assert!(o.contains(Vec3::new(0.0, 0.9, 0.0), 0.0) && !o.contains(Vec3::new(0.9, 0.0, 0.0), 0.0));
        let d = Region::Difference(Box::new(b.clone()), Box::new(s.clone()));
        assert!(d.contains(Vec3::splat(-0.9), 0.0) && !d.contains(Vec3::splat(-0.1), 0.0));
        let i = Region::Intersection(vec![b.clone(), Region::Density { above: 2.0 }]);
        assert!(i.contains(Vec3::splat(-0.5), 3.0) && !i.contains(Vec3::splat(-0.5), 1.0));
        assert!(i.needs_density() && !d.needs_density());
        let vb = Aabb::cube(2.0);
        let ob = o.bounds(vb).unwrap();
        assert!((ob.max - Vec3::new(0.1, 1.0, 0.1)).length() < 1e-5, "{ob:?}");
        assert_eq!(Region::Box { min: [5.0; 3], max: [6.0; 3] }.bounds(vb), None);
        let mut p = vec![];
        Region::Union(vec![Region::Sphere { center: [0.0; 3], radius: -1.0 }, Region::Intersection(vec![])]).problems("region", &mut p);
        assert_eq!(p.len(), 2, "{p:?}");
        assert!(p[0].starts_with("region[0]: Sphere"));
    }
}
