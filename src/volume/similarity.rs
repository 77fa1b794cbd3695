//! Where a volume sits in the world: a similarity `p_world = rotation (scale p_volume) + translation`
//! (the edit language's placements and multi-volume rendering both use it).

use crate::dataset::Aabb;
use glam::{Quat, Vec3};

/// `p_dst = rotation (scale p_src) + translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    pub scale: f32,
    pub rotation: Quat,
    pub translation: Vec3,
}

impl Default for Similarity {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Similarity {
    pub const IDENTITY: Self = Self { scale: 1.0, rotation: Quat::IDENTITY, translation: Vec3::ZERO };

    #[inline]
    pub fn apply(&self, p: Vec3) -> Vec3 {
        self.rotation * (self.scale * p) + self.translation
    }

    /// Rotate and scale a direction (no translation).
    #[inline]
    pub fn apply_vector(&self, v: Vec3) -> Vec3 {
        self.rotation * (self.scale * v)
    }

    #[inline]
    pub fn apply_inverse(&self, q: Vec3) -> Vec3 {
        self.rotation.inverse() * (q - self.translation) / self.scale
    }

    #[inline]
    pub fn apply_inverse_vector(&self, v: Vec3) -> Vec3 {
        self.rotation.inverse() * v / self.scale
    }

    pub fn inverse(&self) -> Self {
        let r = self.rotation.inverse();
        Self { scale: 1.0 / self.scale, rotation: r, translation: -(r * self.translation) / self.scale }
    }

    /// The axis-aligned box holding box `b` mapped by this similarity (its 8 corners).
    pub fn apply_box(&self, b: Aabb) -> Aabb {
        let c0 = self.apply(b.corner(0));
        (1..8).map(|k| self.apply(b.corner(k))).fold(Aabb::new(c0, c0), |acc, q| acc.union(&Aabb::new(q, q)))
    }

    /// `self ∘ inner`: apply `inner`, then `self`.
    pub fn compose(&self, inner: &Similarity) -> Similarity {
        Similarity { scale: self.scale * inner.scale, rotation: (self.rotation * inner.rotation).normalize(), translation: self.apply(inner.translation) }
    }

    pub fn is_identity(&self) -> bool {
        self.scale == 1.0 && self.rotation == Quat::IDENTITY && self.translation == Vec3::ZERO
    }
}


#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compose_applies_inner_first() {
        let a = Similarity { scale: 0.5, rotation: Quat::from_rotation_z(0.7), translation: Vec3::new(1.0, 2.0, 3.0) };
        let b = Similarity { scale: 3.0, rotation: Quat::from_rotation_x(-0.4), translation: Vec3::new(-0.2, 0.1, 0.5) };
        let p = Vec3::new(0.3, -0.8, 0.25);
        let (x, y) = (a.compose(&b).apply(p), a.apply(b.apply(p)));
        assert!((x - y).length() < 1e-5, "{x} vs {y}");
        assert!(Similarity::IDENTITY.compose(&a) == a || (Similarity::IDENTITY.compose(&a).apply(p) - a.apply(p)).length() < 1e-6);
    }
}
