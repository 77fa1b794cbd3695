//! Deformed scene objects, rendered exactly: a world point `x` goes back through the composite's
//! placement (`outer`), the deformation's backward map `D^-1`, and the object's placement
//! (`inner`) into object space, where the primitive's SDF is exact.
//!
//! `g(x) = s_out s_in sdf(inner^-1(D^-1(outer^-1(x)))) / L` is a lower bound of the distance to the
//! deformed surface when `L >= sup ||J_{D^-1}||_2` over the points a step can reach: `d(D^-1(y))`
//! is then `L`-Lipschitz in `y`, so sphere tracing by `g` never overshoots. `L` is the largest
//! `1 / sigma_min(J_D)` over the preimages of a grid over the deformed object's bounding cube grown
//! to twice its size, times [`LIPSCHITZ_SAFETY`].

use super::desc::Shape;
use super::sdf::{shape_half_extents, Similarity};
use crate::deform::{Map, Solver};
use glam::{DMat3, DVec3, Vec3};

/// Factor on the sampled Lipschitz bound (the samples are a grid, not a supremum).
pub const LIPSCHITZ_SAFETY: f64 = 1.15;

/// Newton tolerance of the backward map in scenes (world units).
pub const SCENE_NEWTON_TOL: f64 = 1e-7;

/// A deformation between an object's placement and the world.
#[derive(Clone, Debug, PartialEq)]
pub struct DeformedFrame {
    pub map: Map,
    /// Deformation space from object space (the object's own placement).
    pub inner: Similarity,
    /// World from deformation space (composite placements; the identity in a plain scene).
    pub outer: Similarity,
    /// Bound on `||J_{D^-1}||_2` near the object ([`lipschitz_bound`]).
    pub lipschitz: f32,
    /// World-space bounding box of the deformed object.
    pub world_box: (Vec3, Vec3),
    /// Shade with the undeformed normal at the preimage ([`super::desc::DeformShading::Carried`]).
    pub carried_shading: bool,
}

fn inverse_point(s: &Similarity, p: Vec3) -> Vec3 {
    s.rotation.inverse() * (p - s.translate) / s.scale
}

/// Largest singular value of a 3x3 matrix (power iteration on `M^T M`).
pub fn spectral_norm(m: DMat3) -> f64 {
    let a = m.transpose() * m;
    let mut v = DVec3::new(0.577, 0.578, 0.576);
    let mut l = 0.0;
    for _ in 0..40 {
        let w = a * v;
        l = w.length();
        if l == 0.0 {
            return 0.0;
        }
        v = w / l;
    }
    l.sqrt()
}

/// Box of the deformed object in deformation space: the forward map over the faces of the
/// placed object's box (24 x 24 samples a face), grown by two sample spacings times the largest
/// stretch seen.
fn deformed_box(map: &Map, shape: &Shape, inner: &Similarity) -> (DVec3, DVec3) {
    let h = shape_half_extents(shape).as_dvec3();
    let n = 24;
    let (mut lo, mut hi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
    let mut stretch: f64 = 1.0;
    for face in 0..6 {
        let (k, side) = (face / 2, face % 2);
        let (k1, k2) = ((k + 1) % 3, (k + 2) % 3);
        for i in 0..=n {
            for j in 0..=n {
                let mut p = DVec3::ZERO;
                p[k] = if side == 0 { -h[k] } else { h[k] };
                p[k1] = -h[k1] + 2.0 * h[k1] * i as f64 / n as f64;
                p[k2] = -h[k2] + 2.0 * h[k2] * j as f64 / n as f64;
                let y = inner.transform_point(p.as_vec3()).as_dvec3();
                let q = map.forward(y);
                stretch = stretch.max(spectral_norm(map.jacobian(y)));
                lo = lo.min(q);
                hi = hi.max(q);
            }
        }
    }
    let grow = DVec3::splat(2.0 * stretch * 2.0 * h.max_element() * f64::from(inner.scale) / n as f64);
    (lo - grow, hi + grow)
}

/// `LIPSCHITZ_SAFETY * max 1 / sigma_min(J_D)` over the preimages of a 16^3 grid over the cube
/// about `(lo, hi)` grown to twice its size.
pub fn lipschitz_bound(map: &Map, lo: DVec3, hi: DVec3) -> f64 {
    let c = 0.5 * (lo + hi);
    let half = (hi - lo).max_element();
    let n = 16;
    let mut solver = Solver::new(SCENE_NEWTON_TOL);
    let mut l: f64 = 1.0;
    for z in 0..=n {
        for y in 0..=n {
            solver.reset_hints();
            for x in 0..=n {
                let q = c + half * (DVec3::new(x as f64, y as f64, z as f64) * (2.0 / n as f64) - 1.0);
                let Ok(Some(p)) = map.backward(q, &mut solver) else { continue };
                let j = map.jacobian(p);
                if j.determinant() > 0.0 {
                    l = l.max(spectral_norm(j.inverse()));
                }
            }
        }
    }
    LIPSCHITZ_SAFETY * l
}

impl DeformedFrame {
    pub fn new(map: Map, shape: &Shape, inner: Similarity) -> Self {
        let (lo, hi) = deformed_box(&map, shape, &inner);
        let lipschitz = lipschitz_bound(&map, lo, hi) as f32;
        Self { map, inner, outer: Similarity::IDENTITY, lipschitz, world_box: (lo.as_vec3(), hi.as_vec3()), carried_shading: false }
    }

    /// The frame placed by `world_from_scene` (a composite's placement of the scene).
    pub fn placed(&self, world_from_scene: &Similarity) -> Self {
        let outer = world_from_scene.compose(&self.outer);
        let (lo, hi) = self.world_box;
        let (mut a, mut b) = (Vec3::INFINITY, Vec3::NEG_INFINITY);
        for k in 0..8 {
            let c = Vec3::new(if k & 1 == 0 { lo.x } else { hi.x }, if k & 2 == 0 { lo.y } else { hi.y }, if k & 4 == 0 { lo.z } else { hi.z });
            let w = world_from_scene.transform_point(c);
            a = a.min(w);
            b = b.max(w);
        }
        Self { outer, world_box: (a, b), ..self.clone() }
    }

    /// World point to object space (`None` where the backward map has no preimage).
    pub fn to_object(&self, p_in_world: Vec3) -> Option<Vec3> {
        let y = inverse_point(&self.outer, p_in_world).as_dvec3();
        let mut solver = Solver::new(SCENE_NEWTON_TOL);
        let z = self.map.backward(y, &mut solver).ok().flatten()?;
        Some(inverse_point(&self.inner, z.as_vec3()))
    }

    /// World distance per object-space distance unit, over the Lipschitz bound.
    pub fn distance_scale(&self) -> f32 {
        self.outer.scale * self.inner.scale / self.lipschitz
    }

}
