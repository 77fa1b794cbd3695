//! Camera rigs: seeded camera positions on a sphere or hemisphere, looking at the rig target.
//!
//! Each split draws from its own PCG stream (`Pcg64::new(seed, split)`), so changing the number of
//! training views leaves the validation and test views unchanged.

use super::desc::{Axis, Placing, RigDesc};
use super::SceneError;
use crate::camera::{Camera, Intrinsics};
use glam::Vec3;
use rand::Rng;
use rand_pcg::Pcg64;

/// Dataset splits, in file order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    pub const ALL: [Split; 3] = [Split::Train, Split::Val, Split::Test];
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
    pub(crate) fn stream(self) -> u128 {
        match self {
            Split::Train => 1,
            Split::Val => 2,
            Split::Test => 3,
        }
    }
}

/// Largest image side a rig may ask for.
pub const MAX_SIDE: usize = 16384;
/// Most views per split.
pub const MAX_VIEWS: usize = 100_000;

impl RigDesc {
    /// Number of views in `split`.
    pub fn count(&self, split: Split) -> usize {
        match split {
            Split::Train => self.train,
            Split::Val => self.val,
            Split::Test => self.test,
        }
    }

    /// `k` with `k^2 = spp`.
    pub fn samples_per_axis(&self) -> Result<u32, SceneError> {
        let k = (self.spp as f64).sqrt().round() as u32;
        if self.spp == 0 || self.spp > 4096 || (k as u64) * (k as u64) != self.spp as u64 {
            return Err(SceneError::Rig(format!("spp must be a perfect square (1, 4, 9, ..., 4096), got {}", self.spp)));
        }
        Ok(k)
    }

    /// Check sizes and sampling before any work starts.
    pub fn validate(&self) -> Result<(), SceneError> {
        if self.width == 0 || self.height == 0 || self.width > MAX_SIDE || self.height > MAX_SIDE {
            return Err(SceneError::Rig(format!("resolution must be 1..={MAX_SIDE} per side, got {}x{}", self.width, self.height)));
        }
        if [self.train, self.val, self.test].iter().any(|&n| n > MAX_VIEWS) {
            return Err(SceneError::Rig(format!("at most {MAX_VIEWS} views per split")));
        }
        if let Placing::Hemisphere { min_elevation_deg, azimuth_deg, .. } = self.placing {
            if !(0.0..90.0).contains(&min_elevation_deg) || !azimuth_deg.0.is_finite() || !azimuth_deg.1.is_finite() || azimuth_deg.0 > azimuth_deg.1 {
                return Err(SceneError::Rig("hemisphere needs 0 <= min_elevation_deg < 90 and azimuth min <= max".into()));
            }
        }
        self.validate_noise().map_err(SceneError::Rig)?;
        self.samples_per_axis().map(|_| ())
    }

    /// Check the exposure and pose-noise options.
    pub fn validate_noise(&self) -> Result<(), String> {
        if let Some(x) = self.exposure {
            if !((0.0..=8.0).contains(&x.gain_stops) && (0.0..1.0).contains(&x.white_balance)) {
                return Err("dataset.exposure: needs 0 <= gain_stops <= 8 and 0 <= white_balance < 1".into());
            }
        }
        if let Some(n) = self.pose_noise {
            if !((0.0..=180.0).contains(&n.rotation_deg) && (0.0..=1e6).contains(&n.translation)) {
                return Err("dataset.pose_noise: needs 0 <= rotation_deg <= 180 and 0 <= translation <= 1e6".into());
            }
        }
        Ok(())
    }

    pub fn intrinsics(&self) -> Intrinsics {
        Intrinsics::from_fov_x(self.width, self.height, self.camera_angle_x)
    }

    /// The cameras of one split.
    pub fn cameras(&self, split: Split) -> Vec<Camera> {
        let mut rng = Pcg64::new(self.seed as u128, split.stream());
        let target = Vec3::from(self.target);
        let up = self.world_up();
        let (e1, e2, e3) = frame(up);
        let k = self.intrinsics();
        (0..self.count(split))
            .map(|_| {
                let (u, v): (f32, f32) = (rng.random(), rng.random());
                let (s, phi) = match self.placing {
                    // z uniform in [-1, 1] gives area-uniform directions.
                    Placing::Sphere => (2.0 * u - 1.0, std::f32::consts::TAU * v),
                    Placing::Hemisphere { min_elevation_deg, azimuth_deg, .. } => {
                        let s0 = min_elevation_deg.to_radians().sin();
                        let az = azimuth_deg.0 + (azimuth_deg.1 - azimuth_deg.0) * v;
                        (s0 + (1.0 - s0) * u, az.to_radians())
                    }
                };
                let c = (1.0 - s * s).max(0.0).sqrt();
                let dir = e1 * (c * phi.cos()) + e2 * (c * phi.sin()) + e3 * s;
                Camera::look_at(k, target + dir * self.radius, target, up.unit())
            })
            .collect()
    }
}

/// Right-handed frame `(e1, e2, up)` with the axes after `up` in cyclic order.
pub(crate) fn frame(up: Axis) -> (Vec3, Vec3, Vec3) {
    match up {
        Axis::Z => (Vec3::X, Vec3::Y, Vec3::Z),
        Axis::X => (Vec3::Y, Vec3::Z, Vec3::X),
        Axis::Y => (Vec3::Z, Vec3::X, Vec3::Y),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cameras_sit_on_the_sphere_and_face_the_target() {
        let rig = RigDesc { train: 20, ..RigDesc::default() };
        for cam in rig.cameras(Split::Train) {
            assert!((cam.centre().length() - rig.radius).abs() < 1e-4);
            let (u, v, d) = cam.project(Vec3::ZERO);
            assert!((u - 50.0).abs() < 1e-3 && (v - 50.0).abs() < 1e-3 && (d - rig.radius).abs() < 1e-4);
        }
    }

    #[test]
    fn hemisphere_stays_above_min_elevation_and_splits_are_independent() {
        let placing = Placing::Hemisphere { up: Axis::Z, min_elevation_deg: 20.0, azimuth_deg: (0.0, 90.0) };
        let rig = RigDesc { placing, train: 50, ..RigDesc::default() };
        for cam in rig.cameras(Split::Train) {
            let c = cam.centre() / rig.radius;
            assert!(c.z >= 20f32.to_radians().sin() - 1e-5 && c.x >= -1e-5 && c.y >= -1e-5, "{c}");
        }
        let more = RigDesc { train: 7, ..rig };
        assert_eq!(rig.cameras(Split::Test), more.cameras(Split::Test));
        assert_ne!(rig.cameras(Split::Train)[0], rig.cameras(Split::Test)[0]);
    }

    #[test]
    fn spp_must_be_square() {
        assert_eq!(RigDesc { spp: 9, ..RigDesc::default() }.samples_per_axis().unwrap(), 3);
        assert!(RigDesc { spp: 3, ..RigDesc::default() }.samples_per_axis().is_err());
        assert!(RigDesc { spp: 0, ..RigDesc::default() }.samples_per_axis().is_err());
    }
}
