//! What lies beyond the objects: the environment (sky radiance with an optional far-shell texture)
//! and the infinite ground plane. All radiance is linear RGB; directions are world-space unit vectors.
//!
//! With the rig's world up `u` and its frame `(e1, e2, u)` (+X, +Y, +Z for up +Z):
//!
//! - `s = d.u` (the sine of the elevation), `L_sky(d) = (1 - s) horizon + s zenith` for `s >= 0`,
//!   `(1 + s) horizon - s nadir` below (so `d = u` sees `zenith` exactly, `d.u = 0` `horizon` exactly).
//! - Far shell: azimuth `a = atan2(d.e2, d.e1)` mapped to `[0, 360)` degrees, elevation
//!   `e = asin(s)` in degrees; `Checker` cell parity `floor(a / az) + floor(e / el)`, `Stripes`
//!   `floor(a / az)`; odd cells multiply `L_sky` by `factor`.
//! - Ground: the plane `p.u = height`; a ray `o + t d` meets it at `t = (height - o.u) / (d.u)` when
//!   that is finite and `> 0`. Its albedo texture is read at `(p.e1, p.e2, 0)`; normal `u`.

use super::desc::{Axis, Environment, Ground, Material, Shell, Sky};
use super::rig::frame;
use super::shade::albedo_at;
use glam::Vec3;

/// An [`Environment`] with its frame resolved.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EnvMap {
    pub env: Environment,
    e1: Vec3,
    e2: Vec3,
    up: Vec3,
}

impl EnvMap {
    pub fn new(env: Environment, up: Axis) -> Self {
        let (e1, e2, up) = frame(up);
        Self { env, e1, e2, up }
    }

    /// Sky radiance without the shell texture, for unit direction `d`.
    #[inline]
    pub fn sky(&self, d: Vec3) -> Vec3 {
        let s = d.dot(self.up).clamp(-1.0, 1.0);
        match self.env.sky {
            Sky::Gradient { horizon, zenith, nadir } => {
                let (h, s) = (Vec3::from(horizon), s);
                if s >= 0.0 {
                    h * (1.0 - s) + Vec3::from(zenith) * s
                } else {
                    h * (1.0 + s) + Vec3::from(nadir.unwrap_or(horizon)) * (-s)
                }
            }
        }
    }

    /// Shell texture factor (1 in even cells, `factor` in odd ones) for unit direction `d`.
    #[inline]
    pub fn shell_factor(&self, d: Vec3) -> f32 {
        let Some(shell) = self.env.shell else { return 1.0 };
        let az = d.dot(self.e2).atan2(d.dot(self.e1)).to_degrees().rem_euclid(360.0);
        let el = d.dot(self.up).clamp(-1.0, 1.0).asin().to_degrees();
        let (odd, factor) = match shell {
            Shell::Checker { azimuth_deg, elevation_deg, factor } => {
                (((az / azimuth_deg).floor() as i64 + (el / elevation_deg).floor() as i64).rem_euclid(2) == 1, factor)
            }
            Shell::Stripes { azimuth_deg, factor } => (((az / azimuth_deg).floor() as i64).rem_euclid(2) == 1, factor),
        };
        if odd { factor } else { 1.0 }
    }

    /// Linear radiance seen along unit direction `d` when nothing is hit.
    #[inline]
    pub fn radiance(&self, d: Vec3) -> Vec3 {
        self.sky(d) * self.shell_factor(d)
    }
}

/// A [`Ground`] with its frame resolved.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundPlane {
    pub height: f32,
    pub material: Material,
    e1: Vec3,
    e2: Vec3,
    /// Unit normal (world up).
    pub normal: Vec3,
}

impl GroundPlane {
    pub fn new(g: Ground, up: Axis) -> Self {
        let (e1, e2, normal) = frame(up);
        Self { height: g.height, material: g.material, e1, e2, normal }
    }

    /// Ray parameter of the intersection with the plane, if finite and in `(t_min, inf)`.
    #[inline]
    pub fn intersect(&self, origin: Vec3, dir: Vec3, t_min: f32) -> Option<f32> {
        let dn = dir.dot(self.normal);
        let t = (self.height - origin.dot(self.normal)) / dn;
        (t.is_finite() && t > t_min).then_some(t)
    }

    /// Albedo at a world point on the plane: the texture at `(p.e1, p.e2, 0)`.
    #[inline]
    pub fn albedo(&self, p_in_world: Vec3) -> Vec3 {
        albedo_at(&self.material.albedo, Vec3::new(p_in_world.dot(self.e1), p_in_world.dot(self.e2), 0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::desc::Texture;

    fn env(shell: Option<Shell>) -> EnvMap {
        EnvMap::new(Environment { sky: Sky::Gradient { horizon: [0.8, 0.7, 0.6], zenith: [0.1, 0.3, 0.9], nadir: Some([0.2, 0.2, 0.2]) }, shell }, Axis::Z)
    }

    #[test]
    fn gradient_is_linear_in_the_sine_of_elevation() {
        let e = env(None);
        assert_eq!(e.radiance(Vec3::Z), Vec3::new(0.1, 0.3, 0.9));
        assert_eq!(e.radiance(Vec3::X), Vec3::new(0.8, 0.7, 0.6));
        assert_eq!(e.radiance(-Vec3::Z), Vec3::new(0.2, 0.2, 0.2));
        let d = Vec3::new(0.0, 3f32.sqrt() / 2.0, 0.5); // 30 degrees up: halfway
        assert!((e.radiance(d) - Vec3::new(0.45, 0.5, 0.75)).length() < 1e-6, "{}", e.radiance(d));
        // up +Y uses +Y as the zenith
        let y = EnvMap::new(e.env, Axis::Y);
        assert_eq!(y.radiance(Vec3::Y), Vec3::new(0.1, 0.3, 0.9));
    }

    #[test]
    fn shell_checker_alternates_in_azimuth_and_elevation() {
        let e = env(Some(Shell::Checker { azimuth_deg: 90.0, elevation_deg: 45.0, factor: 0.5 }));
        let at = |az: f32, el: f32| {
            let (a, b) = (az.to_radians(), el.to_radians());
            e.shell_factor(Vec3::new(b.cos() * a.cos(), b.cos() * a.sin(), b.sin()))
        };
        assert_eq!(at(10.0, 10.0), 1.0);
        assert_eq!(at(100.0, 10.0), 0.5);
        assert_eq!(at(100.0, 50.0), 1.0);
        assert_eq!(at(-10.0, 10.0), 0.5); // azimuth 350: cell 3
        assert_eq!(at(10.0, -10.0), 0.5); // elevation cell -1
        let s = env(Some(Shell::Stripes { azimuth_deg: 90.0, factor: 0.25 }));
        assert_eq!(s.radiance(Vec3::new(-1.0, 0.1, 0.0).normalize()), s.sky(Vec3::new(-1.0, 0.1, 0.0).normalize()) * 0.25);
    }

    #[test]
    fn ground_intersection_and_planar_texture() {
        let g = GroundPlane::new(
            Ground { height: -0.9, material: Material { albedo: Texture::Checker { a: [1.0; 3], b: [0.0; 3], scale: 0.5 }, specular: None } },
            Axis::Z,
        );
        let t = g.intersect(Vec3::new(0.0, 0.0, 1.1), Vec3::new(0.6, 0.0, -0.8), 0.0).unwrap();
        assert!((t - 2.5).abs() < 1e-6);
        assert!(g.intersect(Vec3::new(0.0, 0.0, 1.1), Vec3::X, 0.0).is_none()); // parallel
        assert!(g.intersect(Vec3::new(0.0, 0.0, 1.1), Vec3::Z, 0.0).is_none()); // away
        assert_eq!(g.albedo(Vec3::new(0.1, 0.1, -0.9)), Vec3::ONE);
        assert_eq!(g.albedo(Vec3::new(0.6, 0.1, -0.9)), Vec3::ZERO);
        assert_eq!(g.albedo(Vec3::new(-0.1, 0.1, -0.9)), Vec3::ZERO);
    }
}
