//! Which parts of space a set of cameras sees: the union of their view frustums (no occlusion).
//!
//! A point outside every training camera's frustum is crossed by no training ray, so the photos say
//! nothing about it: whatever a volume holds there is left over from initialisation or from a
//! coarser stage's upsampling, and it shows as floaters from any view that looks through it (a
//! camera farther out than the training ones, or one looking up where they looked down).
//! instant-ngp empties such cells of its density grid (`mark_untrained_density_grid`); cnerf
//! empties such vertices of the volume ([`crate::volume::coverage`]).

use super::{Camera, Intrinsics};
use glam::{Mat4, Vec3};

/// The frustums of a set of cameras, each as its `camera_from_world` and intrinsics.
#[derive(Clone, Debug)]
pub struct Coverage {
    cams: Vec<(Mat4, Intrinsics)>,
    centres: Vec<Vec3>,
}

impl Coverage {
    pub fn new(cameras: &[Camera]) -> Self {
        Self { cams: cameras.iter().map(|c| (c.world_from_camera.inverse(), c.intrinsics)).collect(), centres: cameras.iter().map(Camera::centre).collect() }
    }

    /// The cameras' centres (world).
    pub fn centres(&self) -> &[Vec3] {
        &self.centres
    }

    /// Whether some camera sees `p_in_world`: in front of it (camera depth `> 0`) and projecting
    /// into its image, `u` in `[-margin, W + margin]`, `v` in `[-margin, H + margin]` (pixels).
    pub fn sees(&self, p_in_world: Vec3, margin: f32) -> bool {
        self.count(p_in_world, margin, 1) >= 1
    }

    /// How many cameras see `p_in_world` ([`Coverage::sees`]), counted up to `cap`.
    pub fn count(&self, p_in_world: Vec3, margin: f32, cap: usize) -> usize {
        let mut n = 0;
        for (camera_from_world, k) in &self.cams {
            if n >= cap {
                break;
            }
            n += usize::from(Self::in_frustum(camera_from_world, k, p_in_world, margin));
        }
        n
    }

    fn in_frustum(camera_from_world: &Mat4, k: &Intrinsics, p_in_world: Vec3, margin: f32) -> bool {
        {
            let p = camera_from_world.transform_point3(p_in_world);
            let depth = -p.z;
            if depth.is_nan() || depth <= 0.0 {
                return false;
            }
            let (u, v) = (k.cx + k.fx * p.x / depth, k.cy - k.fy * p.y / depth);
            u >= -margin && v >= -margin && u <= k.width as f32 + margin && v <= k.height as f32 + margin
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam(eye: Vec3) -> Camera {
        Camera::look_at(Intrinsics::from_fov_x(64, 48, 0.8), eye, Vec3::ZERO, Vec3::Y)
    }

    #[test]
    fn a_point_is_seen_exactly_inside_the_frustum() {
        let c = Coverage::new(&[cam(Vec3::new(0.0, 0.0, 4.0))]);
        // on the axis in front, and behind the camera
        assert!(c.sees(Vec3::ZERO, 0.0));
        assert!(!c.sees(Vec3::new(0.0, 0.0, 5.0), 0.0));
        // the frustum's half-width at depth 4 is 4 tan(0.4) = 1.6909 (x); its half-height 1.6909 * 48 / 64
        let half_w = 4.0 * 0.4f32.tan();
        assert!(c.sees(Vec3::new(0.99 * half_w, 0.0, 0.0), 0.0));
        assert!(!c.sees(Vec3::new(1.01 * half_w, 0.0, 0.0), 0.0));
        let half_h = half_w * 48.0 / 64.0;
        assert!(c.sees(Vec3::new(0.0, 0.99 * half_h, 0.0), 0.0));
        assert!(!c.sees(Vec3::new(0.0, 1.01 * half_h, 0.0), 0.0));
        // a margin of 2 pixels widens it by 2 pixels' worth at that depth
        let px = half_w / 32.0;
        assert!(c.sees(Vec3::new(half_w + 1.9 * px, 0.0, 0.0), 2.0));
        assert!(!c.sees(Vec3::new(half_w + 2.1 * px, 0.0, 0.0), 2.0));
    }

    #[test]
    fn the_union_of_two_cameras() {
        let c = Coverage::new(&[cam(Vec3::new(0.0, 0.0, 4.0)), cam(Vec3::new(4.0, 0.0, 0.0))]);
        // behind the first camera but in front of the second
        assert!(c.sees(Vec3::new(0.0, 0.0, 1.5), 0.0));
        assert!(!c.sees(Vec3::new(0.0, 3.0, 0.0), 0.0));
        assert!(!Coverage::new(&[]).sees(Vec3::ZERO, 10.0));
    }
}
