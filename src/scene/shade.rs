//! Shading: procedural albedo textures (object space) and ambient + Lambert + Blinn-Phong.
//!
//! `L = albedo * (ambient + max(n.l, 0) * E * v) + k_s * max(n.h, 0)^p * E * v * [n.l > 0]`, with
//! `E = color * intensity`, `v` the shadow visibility (0 or 1), `h = normalize(l + view)`, where
//! `view` points from the surface to the camera. All colours are linear RGB.

use super::desc::{Lighting, Material, Texture};
use glam::Vec3;

/// Albedo at an object-space point.
#[inline]
pub fn albedo_at(tex: &Texture, p_in_object: Vec3) -> Vec3 {
    match *tex {
        Texture::Solid(r, g, b) => Vec3::new(r, g, b),
        Texture::Checker { a, b, scale } => {
            let c = (p_in_object / scale).floor();
            let parity = (c.x as i64 + c.y as i64 + c.z as i64).rem_euclid(2);
            if parity == 0 { Vec3::from(a) } else { Vec3::from(b) }
        }
        Texture::Stripes { a, b, scale, axis } => {
            let c = (p_in_object[axis.index()] / scale).floor() as i64;
            if c.rem_euclid(2) == 0 { Vec3::from(a) } else { Vec3::from(b) }
        }
    }
}

/// Light with its direction normalised and radiance premultiplied.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Light {
    pub to_light: Vec3,
    pub radiance: Vec3,
    pub ambient: Vec3,
    pub shadows: bool,
}

impl Light {
    pub fn new(l: &Lighting) -> Self {
        Self {
            to_light: Vec3::from(l.to_light).normalize(),
            radiance: Vec3::from(l.color) * l.intensity,
            ambient: Vec3::from(l.ambient),
            shadows: l.shadows,
        }
    }
}

/// Outgoing linear radiance at a surface point with unit normal `n`, unit `to_camera`, albedo,
/// and light visibility `visible` (0 in shadow, 1 lit).
#[inline]
pub fn shade(material: &Material, albedo: Vec3, n: Vec3, to_camera: Vec3, light: &Light, visible: f32) -> Vec3 {
    let ndl = n.dot(light.to_light);
    let diffuse = ndl.max(0.0) * visible;
    let mut c = albedo * (light.ambient + light.radiance * diffuse);
    if let Some(s) = material.specular {
        if ndl > 0.0 && visible > 0.0 {
            let h = (light.to_light + to_camera).normalize_or_zero();
            let ndh = n.dot(h).max(0.0);
            c += light.radiance * (s.strength * ndh.powf(s.exponent) * visible);
        }
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::desc::Axis;

    #[test]
    fn checker_and_stripes_alternate() {
        let t = Texture::Checker { a: [1.0; 3], b: [0.0; 3], scale: 0.5 };
        assert_eq!(albedo_at(&t, Vec3::new(0.1, 0.1, 0.1)), Vec3::ONE);
        assert_eq!(albedo_at(&t, Vec3::new(0.6, 0.1, 0.1)), Vec3::ZERO);
        assert_eq!(albedo_at(&t, Vec3::new(-0.1, 0.1, 0.1)), Vec3::ZERO);
        assert_eq!(albedo_at(&t, Vec3::new(-0.1, -0.1, 0.1)), Vec3::ONE);
        let s = Texture::Stripes { a: [1.0; 3], b: [0.0; 3], scale: 0.25, axis: Axis::Z };
        assert_eq!(albedo_at(&s, Vec3::new(5.0, 5.0, 0.3)), Vec3::ZERO);
        assert_eq!(albedo_at(&s, Vec3::new(5.0, 5.0, 0.6)), Vec3::ONE);
    }

    #[test]
    fn blinn_phong_peak_when_light_and_view_coincide_with_normal() {
        let m = Material { albedo: Texture::Solid(0.5, 0.5, 0.5), specular: Some(crate::scene::desc::Specular { strength: 0.3, exponent: 20.0 }) };
        let light = Light { to_light: Vec3::Z, radiance: Vec3::splat(2.0), ambient: Vec3::splat(0.1), shadows: false };
        let c = shade(&m, Vec3::splat(0.5), Vec3::Z, Vec3::Z, &light, 1.0);
        // 0.5 * (0.1 + 2) + 0.3 * 2
        assert!((c.x - (0.5 * 2.1 + 0.6)).abs() < 1e-6);
    }
}
