//! Exact signed distance functions of the primitives (object space) and similarity placements.
//!
//! A similarity `world_from_object: p -> t + R (s p)` scales distances by `s`, so
//! `sdf_world(p) = s * sdf_object(R^T (p - t) / s)` stays exact (1-Lipschitz).

use super::desc::{Placement, Shape};
use glam::{Mat3, Quat, Vec3};

/// `p_world = translate + rotation * (scale * p_object)`, `scale > 0`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    pub scale: f32,
    pub rotation: Quat,
    pub translate: Vec3,
}

impl Similarity {
    pub const IDENTITY: Self = Self { scale: 1.0, rotation: Quat::IDENTITY, translate: Vec3::ZERO };

    /// From a description (scale, then rotate, then translate). Axis and scale must be validated first.
    pub fn from_placement(p: &Placement) -> Self {
        let rotation = match p.rotate {
            Some(r) => Quat::from_axis_angle(Vec3::from(r.axis).normalize(), r.degrees.to_radians()),
            None => Quat::IDENTITY,
        };
        Self { scale: p.scale, rotation, translate: Vec3::from(p.translate) }
    }

    /// `self ∘ inner`: apply `inner` first, then `self`. The rotation product is not renormalised,
    /// so composing with an identity placement is bit-exact.
    pub fn compose(&self, inner: &Similarity) -> Similarity {
        Similarity {
            scale: self.scale * inner.scale,
            rotation: self.rotation * inner.rotation,
            translate: self.translate + self.rotation * (self.scale * inner.translate),
        }
    }

    pub fn transform_point(&self, p: Vec3) -> Vec3 {
        self.translate + self.rotation * (self.scale * p)
    }
}

/// Object-space distance to a primitive's surface (negative inside).
#[inline]
pub fn shape_sdf(shape: &Shape, p: Vec3) -> f32 {
    match *shape {
        Shape::Sphere { radius } => p.length() - radius,
        Shape::Box { half_extents } => box_sdf(p, Vec3::from(half_extents)),
        Shape::RoundedBox { half_extents, radius } => box_sdf(p, Vec3::from(half_extents) - Vec3::splat(radius)) - radius,
        Shape::Torus { major, minor } => {
            let q = glam::Vec2::new(glam::Vec2::new(p.x, p.y).length() - major, p.z);
            q.length() - minor
        }
        Shape::Cylinder { radius, half_height } => {
            let d = glam::Vec2::new(glam::Vec2::new(p.x, p.y).length() - radius, p.z.abs() - half_height);
            d.x.max(d.y).min(0.0) + d.max(glam::Vec2::ZERO).length()
        }
    }
}

/// Exact box SDF: `|max(q, 0)| + min(max_i q_i, 0)` with `q = |p| - b`.
#[inline]
fn box_sdf(p: Vec3, b: Vec3) -> f32 {
    let q = p.abs() - b;
    q.max(Vec3::ZERO).length() + q.max_element().min(0.0)
}

/// Object-space half extents of an axis-aligned box containing the primitive.
pub fn shape_half_extents(shape: &Shape) -> Vec3 {
    match *shape {
        Shape::Sphere { radius } => Vec3::splat(radius),
        Shape::Box { half_extents } | Shape::RoundedBox { half_extents, .. } => Vec3::from(half_extents),
        Shape::Torus { major, minor } => Vec3::new(major + minor, major + minor, minor),
        Shape::Cylinder { radius, half_height } => Vec3::new(radius, radius, half_height),
    }
}

/// Object-space radius of a sphere about the origin containing the primitive.
pub fn shape_bounding_radius(shape: &Shape) -> f32 {
    match *shape {
        Shape::Sphere { radius } => radius,
        Shape::Torus { major, minor } => major + minor,
        _ => shape_half_extents(shape).length(),
    }
}

/// World-space AABB `(min, max)` of a placed primitive: the tighter per axis of the transformed
/// object box and the bounding sphere.
pub fn world_aabb(shape: &Shape, w: &Similarity) -> (Vec3, Vec3) {
    let h = shape_half_extents(shape) * w.scale;
    let m = Mat3::from_quat(w.rotation);
    // |R| h gives the half extents of the rotated box.
    let abs_m = Mat3::from_cols(m.x_axis.abs(), m.y_axis.abs(), m.z_axis.abs());
    let box_half = abs_m * h;
    let sphere_half = Vec3::splat(shape_bounding_radius(shape) * w.scale);
    let half = box_half.min(sphere_half);
    (w.translate - half, w.translate + half)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distances_at_known_points() {
        let s = Shape::Sphere { radius: 0.5 };
        assert!((shape_sdf(&s, Vec3::new(1.0, 0.0, 0.0)) - 0.5).abs() < 1e-7);
        let b = Shape::Box { half_extents: [1.0, 2.0, 3.0] };
        assert!((shape_sdf(&b, Vec3::new(2.0, 0.0, 0.0)) - 1.0).abs() < 1e-7);
        assert!((shape_sdf(&b, Vec3::new(2.0, 3.0, 0.0)) - 2f32.sqrt()).abs() < 1e-6);
        assert!((shape_sdf(&b, Vec3::ZERO) + 1.0).abs() < 1e-7);
        let rb = Shape::RoundedBox { half_extents: [1.0, 1.0, 1.0], radius: 0.25 };
        assert!((shape_sdf(&rb, Vec3::new(1.5, 0.0, 0.0)) - 0.5).abs() < 1e-6);
        let t = Shape::Torus { major: 1.0, minor: 0.25 };
        assert!((shape_sdf(&t, Vec3::new(0.0, 1.0, 0.5)) - 0.25).abs() < 1e-6);
        let c = Shape::Cylinder { radius: 0.5, half_height: 1.0 };
        assert!((shape_sdf(&c, Vec3::new(0.0, 0.0, 1.5)) - 0.5).abs() < 1e-6);
        assert!((shape_sdf(&c, Vec3::new(1.0, 0.0, 0.0)) - 0.5).abs() < 1e-6);
        assert!((shape_sdf(&c, Vec3::new(0.0, 0.0, 0.0)) + 0.5).abs() < 1e-6);
    }

    #[test]
    fn compose_matches_sequential_application() {
        let a = Similarity { scale: 2.0, rotation: Quat::from_rotation_z(0.7), translate: Vec3::new(0.1, 0.2, 0.3) };
        let b = Similarity { scale: 0.5, rotation: Quat::from_rotation_x(-0.3), translate: Vec3::new(-1.0, 0.5, 2.0) };
        let p = Vec3::new(0.3, -0.4, 0.9);
        let direct = a.transform_point(b.transform_point(p));
        assert!((a.compose(&b).transform_point(p) - direct).length() < 1e-5);
    }
}
