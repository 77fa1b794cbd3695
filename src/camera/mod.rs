//! Pinhole cameras in the NeRF-synthetic / OpenGL convention.
//!
//! `world_from_camera` maps camera space (looking down −Z, +Y up, +X right) to world space. Pixel
//! `(i, j)` (column, row; row 0 at the top) is sampled at its centre `(i + 0.5, j + 0.5)`:
//! `dir_in_camera = ((i + 0.5 - cx) / fx, -(j + 0.5 - cy) / fy, -1)`.

pub mod coverage;

use glam::{Mat3, Mat4, Vec3};
use serde::{Deserialize, Serialize};

/// Intrinsics in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub width: usize,
    pub height: usize,
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
}

impl Intrinsics {
    /// From a horizontal field of view: `focal = 0.5 W / tan(0.5 camera_angle_x)`, centred principal point.
    pub fn from_fov_x(width: usize, height: usize, camera_angle_x: f32) -> Self {
        let f = 0.5 * width as f32 / (0.5 * camera_angle_x).tan();
        Self { width, height, fx: f, fy: f, cx: 0.5 * width as f32, cy: 0.5 * height as f32 }
    }

    /// Scale for an image downscaled by `factor` (area filter: pixel `i` covers `[i f, (i+1) f)`).
    pub fn downscaled(&self, factor: usize) -> Self {
        let s = 1.0 / factor as f32;
        Self {
            width: self.width / factor,
            height: self.height / factor,
            fx: self.fx * s,
            fy: self.fy * s,
            cx: self.cx * s,
            cy: self.cy * s,
        }
    }

    /// Horizontal field of view in radians.
    pub fn fov_x(&self) -> f32 {
        2.0 * (0.5 * self.width as f32 / self.fx).atan()
    }
}

/// A ray with unit direction; `t` is distance along it in world units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    pub origin: Vec3,
    pub dir: Vec3,
    /// Camera z-depth per unit of `t` (`-dir_in_camera.z` of the unit direction): `z = t * z_per_t`.
    pub z_per_t: f32,
}

/// A camera: intrinsics plus its pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub intrinsics: Intrinsics,
    pub world_from_camera: Mat4,
}

impl Camera {
    /// Unit direction in camera space through pixel coordinates `(u, v)` (pixel units, not centred).
    pub fn dir_in_camera(&self, u: f32, v: f32) -> Vec3 {
        let k = &self.intrinsics;
        Vec3::new((u - k.cx) / k.fx, -(v - k.cy) / k.fy, -1.0).normalize()
    }

    /// The ray through the centre of pixel `(i, j)`.
    pub fn pixel_ray(&self, i: usize, j: usize) -> Ray {
        self.ray_at(i as f32 + 0.5, j as f32 + 0.5)
    }

    /// The ray through continuous pixel coordinates `(u, v)`.
    pub fn ray_at(&self, u: f32, v: f32) -> Ray {
        let d_cam = self.dir_in_camera(u, v);
        let rot = Mat3::from_mat4(self.world_from_camera);
        let dir = (rot * d_cam).normalize();
        Ray { origin: self.world_from_camera.w_axis.truncate(), dir, z_per_t: -d_cam.z }
    }

    /// Camera centre in world space.
    pub fn centre(&self) -> Vec3 {
        self.world_from_camera.w_axis.truncate()
    }

    /// Project a world point to continuous pixel coordinates and camera depth (`> 0` in front).
    pub fn project(&self, p_in_world: Vec3) -> (f32, f32, f32) {
        let p = self.world_from_camera.inverse().transform_point3(p_in_world);
        let k = &self.intrinsics;
        let depth = -p.z;
        (k.cx + k.fx * p.x / depth, k.cy - k.fy * p.y / depth, depth)
    }

    /// A camera at `eye` looking at `target` with world `up` (OpenGL look-at, camera-to-world).
    pub fn look_at(intrinsics: Intrinsics, eye: Vec3, target: Vec3, up: Vec3) -> Self {
        let back = (eye - target).normalize(); // camera +Z points away from the target
        let mut right = up.cross(back);
        if right.length_squared() < 1e-12 {
            right = Vec3::X.cross(back);
            if right.length_squared() < 1e-12 {
                right = Vec3::Y.cross(back);
            }
        }
        let right = right.normalize();
        let cam_up = back.cross(right);
        let m = Mat4::from_cols(right.extend(0.0), cam_up.extend(0.0), back.extend(0.0), eye.extend(1.0));
        Self { intrinsics, world_from_camera: m }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k() -> Intrinsics {
        Intrinsics::from_fov_x(200, 100, 0.69)
    }

    #[test]
    fn identity_centre_ray_points_down_minus_z() {
        let c = Camera { intrinsics: Intrinsics::from_fov_x(2, 2, 1.0), world_from_camera: Mat4::IDENTITY };
        // the image centre lies on the corner of the 4 central pixels; use a continuous coordinate
        let r = c.ray_at(1.0, 1.0);
        assert!((r.dir - Vec3::NEG_Z).length() < 1e-7);
        assert_eq!(r.z_per_t, 1.0);
        // pixel (0, 0) is top-left: x < 0, y > 0
        let r = c.pixel_ray(0, 0);
        assert!(r.dir.x < 0.0 && r.dir.y > 0.0);
    }

    #[test]
    fn focal_from_angle() {
        let k = Intrinsics::from_fov_x(200, 200, 0.6911112);
        assert!((k.fx - 100.0 / (0.3455556f32).tan()).abs() < 1e-3);
        assert!((k.fov_x() - 0.6911112).abs() < 1e-6);
    }

    #[test]
    fn project_unproject_round_trip() {
        let cam = Camera::look_at(k(), Vec3::new(3.0, 1.0, 2.0), Vec3::ZERO, Vec3::Z);
        for (u, v) in [(0.5, 0.5), (17.25, 80.0), (199.5, 99.5)] {
            let r = cam.ray_at(u, v);
            let p = r.origin + r.dir * 2.7;
            let (pu, pv, depth) = cam.project(p);
            assert!((pu - u).abs() < 1e-3 && (pv - v).abs() < 1e-3, "{u},{v} -> {pu},{pv}");
            assert!((depth - 2.7 * r.z_per_t).abs() < 1e-4);
        }
    }

    #[test]
    fn look_at_faces_target() {
        let cam = Camera::look_at(k(), Vec3::new(0.0, -4.0, 0.0), Vec3::ZERO, Vec3::Z);
        let (u, v, d) = cam.project(Vec3::ZERO);
        assert!((u - 100.0).abs() < 1e-4 && (v - 50.0).abs() < 1e-4 && (d - 4.0).abs() < 1e-5);
        let (_, v_up, _) = cam.project(Vec3::new(0.0, 0.0, 0.5));
        assert!(v_up < 50.0, "world up projects upwards");
    }
}
