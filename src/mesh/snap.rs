//! Where a vertex of a density's level set should sit: where light arriving along the vertex's
//! normal has been absorbed by a given fraction (its opacity), whatever the steepness of the
//! density there.
//!
//! A trained density rises over a fringe of a voxel or more, so one level of the density lies
//! outside the surface where the fringe is soft and inside it where the fringe is steep.
//! [`snap_to_ray_opacity`] moves each vertex `p` (outward unit normal `n`) along its normal to
//! the point where a ray coming in along `-n` has gathered opacity `A`, i.e. optical depth
//! `tau* = -ln(1 - A)`:
//!
//! - the ray starts at `a = p + s_out n`, where `s_out ≤ reach` is as far out as the field stays
//!   below the level (so a neighbouring object just outside is not marched through);
//! - `tau(t) = ∫_0^t sigma(a - s n) ds`, trapezoid rule in steps of a quarter of the field's
//!   spacing, over `t ≤ s_out + reach`; the crossing of `tau*` is interpolated linearly in the step;
//! - a ray that never gathers `tau*` (a thin, faint wall) leaves its vertex where it is.
//!
//! `A = 1/2` is the median of the ray's termination depth; measured against exact surfaces, the
//! trained volumes' surfaces lie nearer the start of the rise
//! ([`super::extract::DEFAULT_RAY_OPACITY`]).
//!
//! `sigma` is the trilinear interpolation of the sampled density field (per world unit), the
//! same field marching cubes ran on, cavities filled.

use super::marching::ScalarGrid;
use glam::Vec3;
use rayon::prelude::*;

/// Optical depth at which transmittance is one half (tests).
#[cfg(test)]
const HALF_TAU: f32 = std::f32::consts::LN_2;

/// What [`snap_to_ray_opacity`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SnapReport {
    /// Vertices moved to their point.
    pub moved: usize,
    /// Vertices left in place: their ray gathered less than `tau*` within reach, or they were
    /// excluded (caps on the box).
    pub kept: usize,
    /// Mean signed move along the outward normal, world units (negative: inward).
    pub mean_shift: f32,
}

/// The point along `-n` where vertex `p`'s ray has gathered optical depth `target`
/// ([module docs](self)): the signed distance to move along `n` (negative: inward), or `None` if
/// the ray stays too faint.
pub fn ray_opacity_shift(field: &ScalarGrid, level: f32, p: Vec3, n: Vec3, reach: f32, target: f32) -> Option<f32> {
    let dt = 0.25 * field.spacing.min_element();
    let steps = (reach / dt).ceil().max(1.0) as usize;
    // as far out as the field stays below the level
    let mut s_out = 0.0;
    for k in 1..=steps {
        let s = (k as f32 * dt).min(reach);
        if field.sample(p + n * s) >= level {
            break;
        }
        s_out = s;
    }
    let a = p + n * s_out;
    let length = s_out + reach;
    let (mut t, mut prev, mut tau) = (0.0f32, field.sample(a), 0.0f32);
    while t < length {
        let tn = (t + dt).min(length);
        let v = field.sample(a - n * tn);
        let d = 0.5 * (prev + v) * (tn - t);
        if tau + d >= target {
            // tau is quadratic in the step under a linear sigma; linear interpolation is within
            // a quarter spacing, far below the fringe it corrects
            let f = ((target - tau) / d).clamp(0.0, 1.0);
            return Some(s_out - (t + f * (tn - t)));
        }
        (t, prev, tau) = (tn, v, tau + d);
    }
    None
}

/// Move every vertex for which `movable` holds to where its ray has gathered `opacity` in (0, 1)
/// ([module docs](self)), looking at most `reach` (world units) either side of the level.
pub fn snap_to_ray_opacity(field: &ScalarGrid, level: f32, positions: &mut [Vec3], normals: &[Vec3], reach: f32, opacity: f32, movable: impl Fn(Vec3) -> bool + Sync) -> SnapReport {
    let target = crate::math::composite::tau_from_alpha(opacity);
    let shifts: Vec<Option<f32>> = positions
        .par_iter()
        .zip(normals.par_iter())
        .map(|(&p, &n)| if n.length_squared() > 0.5 && movable(p) { ray_opacity_shift(field, level, p, n, reach, target) } else { None })
        .collect();
    let mut rep = SnapReport::default();
    let mut total = 0.0f64;
    for ((p, n), s) in positions.iter_mut().zip(normals).zip(&shifts) {
        match s {
            Some(s) => {
                *p += *n * *s;
                rep.moved += 1;
                total += *s as f64;
            }
            None => rep.kept += 1,
        }
    }
    rep.mean_shift = if rep.moved > 0 { (total / rep.moved as f64) as f32 } else { 0.0 };
    rep
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A slab `z < 0` of density rising linearly from 0 at `z = w` to `k w` at `z = 0`, then
    /// constant: the optical depth from outside reaches `ln 2` at `z` with
    /// `k (w - z)^2 / 2 = ln 2` when that lies in the ramp.
    fn ramp(k: f32, w: f32) -> ScalarGrid {
        let n = [9, 9, 81];
        let spacing = Vec3::splat(0.01);
        let origin = Vec3::new(-0.04, -0.04, -0.4);
        let mut g = ScalarGrid { n, origin, spacing, values: vec![0.0; n[0] * n[1] * n[2]] };
        for z in 0..n[2] {
            let wz = origin.z + z as f32 * spacing.z;
            let v = if wz >= w { 0.0 } else if wz >= 0.0 { k * (w - wz) } else { k * w };
            for y in 0..n[1] {
                for x in 0..n[0] {
                    let i = g.index(x, y, z);
                    g.values[i] = v;
                }
            }
        }
        g
    }

    #[test]
    fn a_vertex_on_a_soft_ramp_moves_to_half_transmittance() {
        // the ramp's top 0.1 (z in [0, 0.1]) rises to k w = 1000 per unit; tau = ln 2 at z = 0.0882
        let (k, w) = (10_000.0, 0.1);
        let g = ramp(k, w);
        let expect_z = w - (2.0 * HALF_TAU / k).sqrt();
        // a low level (20 per unit, at z = 0.098) lies outside: the vertex moves inward
        let p = Vec3::new(0.0, 0.0, w - 20.0 / k);
        let s = ray_opacity_shift(&g, 20.0, p, Vec3::Z, 0.1, HALF_TAU).expect("dense enough");
        assert!((p.z + s - expect_z).abs() < 1e-3 && s < 0.0, "moved to z = {}, expected {expect_z}", p.z + s);
        // a high level (700 per unit, at z = 0.03) lies inside: the vertex moves outward
        let deep = Vec3::new(0.0, 0.0, 0.03);
        let s2 = ray_opacity_shift(&g, k * (w - 0.03), deep, Vec3::Z, 0.1, HALF_TAU).unwrap();
        assert!((deep.z + s2 - expect_z).abs() < 1e-3 && s2 > 0.0, "{s2}");
    }

    #[test]
    fn a_faint_wall_keeps_its_vertex_and_a_neighbour_outside_is_not_marched() {
        // faint: the ramp rises to 2 per unit: tau within reach is 0.2 < ln 2
        let g = ramp(20.0, 0.1);
        assert_eq!(ray_opacity_shift(&g, 1.0, Vec3::new(0.0, 0.0, 0.05), Vec3::Z, 0.1, HALF_TAU), None);
        // a dense object right above the ramp (z in [0.1, 0.2)): the vertex at the level 200
        // (z = 0.08) starts its ray below the object, at z = 0.09, where the field is still
        // below the level; marching from 0.1 further out would stop inside the object
        let mut g = ramp(10_000.0, 0.1);
        let layer = g.n[0] * g.n[1];
        for z in 0..g.n[2] {
            if (0.1..0.2).contains(&(g.origin.z + z as f32 * g.spacing.z + 1e-6)) {
                g.values[z * layer..(z + 1) * layer].fill(1e5);
            }
        }
        let p = Vec3::new(0.0, 0.0, 0.08);
        let s = ray_opacity_shift(&g, 200.0, p, Vec3::Z, 0.1, HALF_TAU).unwrap();
        // tau from z = 0.09 down: k ((0.1 - z)^2 - 0.01^2) / 2 = ln 2
        let expect_z = 0.1 - (2.0 * HALF_TAU / 10_000.0f32 + 1e-4).sqrt();
        assert!((p.z + s - expect_z).abs() < 1e-3, "moved to {}, expected {expect_z}", p.z + s);
    }

    #[test]
    fn only_movable_vertices_move() {
        let g = ramp(10_000.0, 0.1);
        let mut pos = vec![Vec3::new(0.0, 0.0, 0.098), Vec3::new(0.01, 0.0, 0.098)];
        let rep = snap_to_ray_opacity(&g, 20.0, &mut pos, &[Vec3::Z, Vec3::Z], 0.1, 0.5, |p| p.x < 0.005);
        assert_eq!((rep.moved, rep.kept), (1, 1));
        assert!(pos[0].z < 0.095 && pos[1].z == 0.098 && rep.mean_shift < 0.0, "{pos:?} {rep:?}");
    }
}
