//! Capture-like imperfections of a rig, seeded: per-image colour factors ([`Exposure`]) and noisy
//! recorded poses ([`PoseNoise`]).
//!
//! Each draws from its own PCG stream per split (`Pcg64::new(seed, 16 + s)` for exposure,
//! `Pcg64::new(seed, 32 + s)` for poses, `s` = 1, 2, 3 for train, val, test), so they never shift the
//! camera positions and changing one split's size leaves the other splits' draws alone.
//!
//! - Exposure (every split): `f_c = 2^u (1 + v_c)`, `u ~ U[-gain_stops, gain_stops]`,
//!   `v_c ~ U[-white_balance, white_balance]`, multiplying linear radiance before sRGB encoding.
//! - Pose noise (train only; val and test record their true poses): recorded rotation `Q R`, with `Q`
//!   a turn by `U[0, rotation_deg]` about a uniformly random unit axis, recorded centre `c + r w`,
//!   `r ~ U[0, translation]`, `w` uniform on the unit sphere.

use super::desc::{Exposure, PoseNoise, RigDesc};
use super::rig::Split;
use crate::camera::Camera;
use crate::io::RgbaImage;
use glam::{Mat3, Mat4, Quat, Vec3};
use rand::Rng;
use rand_pcg::Pcg64;

/// Per-channel factors of one image and the draws behind them.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ColourFactors {
    /// `2^u`.
    pub gain: f32,
    /// `1 + v_c`.
    pub white_balance: [f32; 3],
    /// `gain * white_balance[c]`: what multiplies linear radiance.
    pub factors: [f32; 3],
}

/// The colour factors of every view of `split` (`None` without [`Exposure`]).
pub fn colour_factors(rig: &RigDesc, split: Split) -> Option<Vec<ColourFactors>> {
    let Exposure { gain_stops, white_balance } = rig.exposure?;
    let mut rng = Pcg64::new(rig.seed as u128, 16 + split.stream());
    let mut sym = |h: f32| h * (2.0 * rng.random::<f32>() - 1.0);
    Some(
        (0..rig.count(split))
            .map(|_| {
                let gain = 2f32.powf(sym(gain_stops));
                let wb = [1.0 + sym(white_balance), 1.0 + sym(white_balance), 1.0 + sym(white_balance)];
                ColourFactors { gain, white_balance: wb, factors: wb.map(|w| gain * w) }
            })
            .collect(),
    )
}

/// Multiply the linear colour channels of `img` by `f` (alpha untouched).
pub fn apply_factors(img: &mut RgbaImage, f: [f32; 3]) {
    for p in &mut img.pixels {
        for c in 0..3 {
            p[c] *= f[c];
        }
    }
}

/// Uniform unit vector from two uniforms.
fn unit(u: f32, v: f32) -> Vec3 {
    let z = 2.0 * u - 1.0;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let phi = std::f32::consts::TAU * v;
    Vec3::new(r * phi.cos(), r * phi.sin(), z)
}

/// The poses recorded for `cameras` of `split`: perturbed for train with [`PoseNoise`], else the cameras.
pub fn recorded_poses(rig: &RigDesc, split: Split, cameras: &[Camera]) -> Vec<Camera> {
    let Some(PoseNoise { rotation_deg, translation }) = rig.pose_noise.filter(|_| split == Split::Train) else {
        return cameras.to_vec();
    };
    let mut rng = Pcg64::new(rig.seed as u128, 32 + split.stream());
    cameras
        .iter()
        .map(|cam| {
            let axis = unit(rng.random(), rng.random());
            let angle = (rotation_deg * rng.random::<f32>()).to_radians();
            let dir = unit(rng.random(), rng.random());
            let len = translation * rng.random::<f32>();
            let q = Mat3::from_quat(Quat::from_axis_angle(axis, angle));
            let r = q * Mat3::from_mat4(cam.world_from_camera);
            let c = cam.centre() + dir * len;
            Camera { intrinsics: cam.intrinsics, world_from_camera: Mat4::from_cols(r.x_axis.extend(0.0), r.y_axis.extend(0.0), r.z_axis.extend(0.0), c.extend(1.0)) }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn factors_are_seeded_and_within_bounds() {
        let rig = RigDesc { exposure: Some(Exposure { gain_stops: 0.5, white_balance: 0.1 }), train: 200, ..RigDesc::default() };
        let f = colour_factors(&rig, Split::Train).unwrap();
        assert_eq!(f, colour_factors(&rig, Split::Train).unwrap());
        assert_ne!(f[..10], colour_factors(&rig, Split::Test).unwrap()[..]);
        for c in &f {
            assert!(c.gain >= 2f32.powf(-0.5) && c.gain <= 2f32.powf(0.5));
            assert!(c.white_balance.iter().all(|w| (0.9..=1.1).contains(w)));
            assert_eq!(c.factors, c.white_balance.map(|w| c.gain * w));
        }
        // the draws fill the range (not all at 1)
        assert!(f.iter().any(|c| c.gain > 1.3) && f.iter().any(|c| c.gain < 0.77));
        assert!(colour_factors(&RigDesc::default(), Split::Train).is_none());
    }
}
