//! Placements of edit operations: a similarity `p_dst = R (s (p - c)) + c + t`, that is **scale,
//! then rotate, about the pivot `c`, then translate** (all in world units of the volumes), after an
//! optional deformation `deform` in the source's space: `p_dst = S(D(p_src))`.

pub use crate::volume::Similarity;
use crate::deform::Deformation;
use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};

/// Right-handed rotation by `degrees` about `axis` (any non-zero length).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rotation {
    pub axis: [f32; 3],
    pub degrees: f32,
}

impl Rotation {
    pub fn quat(&self) -> Quat {
        Quat::from_axis_angle(Vec3::from(self.axis).normalize(), self.degrees.to_radians())
    }

    /// Why the rotation is unusable, if it is.
    pub fn problem(&self) -> Option<String> {
        let a = Vec3::from(self.axis);
        if !a.is_finite() || !self.degrees.is_finite() {
            return Some("rotation: axis and degrees must be finite".into());
        }
        (a.length() < 1e-6).then(|| format!("rotation: the axis {:?} has zero length", self.axis))
    }
}

/// How a region is placed: `deform` first (in the source's space; its pivots default to the
/// centre of the region's bounds), then `translate`, `rotate`, uniform `scale`, about `pivot`
/// (default: the centre of the region's bounds). Every field is optional; the default is the
/// identity. A placement with a deformation is resampled into its destination at once (instances
/// keep similarities only).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Transform {
    pub translate: [f32; 3],
    pub rotate: Option<Rotation>,
    /// Uniform scale, `> 0`.
    pub scale: f32,
    pub pivot: Option<[f32; 3]>,
    /// A non-rigid deformation applied before the similarity ([`crate::deform`]).
    pub deform: Option<Deformation>,
}

impl Default for Transform {
    fn default() -> Self {
        Self { translate: [0.0; 3], rotate: None, scale: 1.0, pivot: None, deform: None }
    }
}

impl Transform {
    pub fn translation(t: Vec3) -> Self {
        Self { translate: t.to_array(), ..Default::default() }
    }

    /// Why the transform is degenerate, if it is (scale not positive, non-finite numbers, zero axis).
    pub fn problem(&self) -> Option<String> {
        if !Vec3::from(self.translate).is_finite() {
            return Some(format!("translate {:?} is not finite", self.translate));
        }
        if !(self.scale.is_finite() && self.scale > 1e-4 && self.scale < 1e4) {
            return Some(format!("scale {} is degenerate: expected a finite value in (1e-4, 1e4)", self.scale));
        }
        if let Some(p) = self.pivot {
            if !Vec3::from(p).is_finite() {
                return Some(format!("pivot {p:?} is not finite"));
            }
        }
        self.rotate.and_then(|r| r.problem())
    }

    /// The similarity this transform stands for, with `default_pivot` where no pivot is given.
    pub fn similarity(&self, default_pivot: Vec3) -> Similarity {
        let c = self.pivot.map(Vec3::from).unwrap_or(default_pivot);
        let rotation = self.rotate.map(|r| r.quat()).unwrap_or(Quat::IDENTITY);
        let s = self.scale;
        Similarity { scale: s, rotation, translation: c + Vec3::from(self.translate) - rotation * (s * c) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn order_is_scale_rotate_about_pivot_then_translate() {
        let t = Transform { translate: [1.0, 0.0, 0.0], rotate: Some(Rotation { axis: [0.0, 0.0, 2.0], degrees: 90.0 }), scale: 2.0, pivot: Some([0.0, 1.0, 0.0]), deform: None };
        let s = t.similarity(Vec3::ZERO);
        // p - c = (1, 0, 0) -> scaled (2, 0, 0) -> rotated (0, 2, 0) -> + c + t = (1, 3, 0)
        let q = s.apply(Vec3::new(1.0, 1.0, 0.0));
        assert!((q - Vec3::new(1.0, 3.0, 0.0)).length() < 1e-5, "{q}");
        assert!((s.apply_inverse(q) - Vec3::new(1.0, 1.0, 0.0)).length() < 1e-5);
        assert!((s.inverse().apply(q) - Vec3::new(1.0, 1.0, 0.0)).length() < 1e-5);
        // the pivot stays put up to the translation
        assert!((s.apply(Vec3::new(0.0, 1.0, 0.0)) - Vec3::new(1.0, 1.0, 0.0)).length() < 1e-5);
    }

    #[test]
    fn degenerate_transforms_are_named() {
        assert!(Transform { scale: 0.0, ..Default::default() }.problem().unwrap().contains("scale"));
        assert!(Transform { scale: f32::NAN, ..Default::default() }.problem().is_some());
        assert!(Transform { rotate: Some(Rotation { axis: [0.0; 3], degrees: 10.0 }), ..Default::default() }.problem().unwrap().contains("zero length"));
        assert!(Transform::default().problem().is_none());
        assert!(Transform::default().similarity(Vec3::ONE).is_identity());
    }
}
