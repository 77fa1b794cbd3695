//! Where a dataset's cameras stood, seen from a scene's centre: the range of their distances,
//! elevations and azimuths. Orbits that follow it (`render --orbit`, the viewer) look at the scene
//! only from where photographs were taken, instead of circling to the backs of walls no image saw.
//!
//! With `u` the up axis and `(a, b)` the horizontal axes of [`UpAxis`] (`a × b = u`), a camera at
//! `c` has distance `|c − o|`, elevation `asin(d·u)` and azimuth `atan2(d·b, d·a)` (degrees), `d`
//! the unit direction from the centre `o` to `c`. The azimuth range is the shortest arc holding
//! every camera's azimuth: the complement of the widest gap between neighbours.

use super::camera_path::{Orbit, UpAxis};
use crate::camera::Camera;
use crate::dataset::Aabb;
use glam::Vec3;

/// Gap (degrees) below which the cameras count as circling the whole way round.
pub const FULL_CIRCLE_GAP_DEG: f32 = 45.0;

/// The range of a set of cameras about a centre.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct CameraRange {
    pub centre: [f32; 3],
    /// Min, median, max distance from the centre.
    pub distance: [f32; 3],
    /// Min, median, max elevation, degrees.
    pub elevation_deg: [f32; 3],
    /// The azimuth arc `[start, end]`, degrees, `start <= end < start + 360`; `full` when the
    /// widest gap is below [`FULL_CIRCLE_GAP_DEG`].
    pub azimuth_deg: [f32; 2],
    pub full: bool,
    /// Median horizontal field of view, radians.
    pub fov_x: f32,
    pub cameras: usize,
}

/// The horizontal axes of an up axis (`a × b = up`).
pub fn horizontal_axes(up: UpAxis) -> (Vec3, Vec3) {
    match up {
        UpAxis::Z => (Vec3::X, Vec3::Y),
        UpAxis::Y => (Vec3::Z, Vec3::X),
    }
}

fn median(mut v: Vec<f32>) -> f32 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

impl CameraRange {
    /// The range of `cameras` about `centre` (`None` without cameras).
    pub fn of(cameras: &[Camera], centre: Vec3, up: UpAxis) -> Option<Self> {
        if cameras.is_empty() {
            return None;
        }
        let (a, b) = horizontal_axes(up);
        let u = up.vector();
        let mut dist = vec![];
        let mut elev = vec![];
        let mut az = vec![];
        for c in cameras {
            let v = c.centre() - centre;
            let d = v.normalize_or_zero();
            dist.push(v.length());
            elev.push(d.dot(u).clamp(-1.0, 1.0).asin().to_degrees());
            az.push(d.dot(b).atan2(d.dot(a)).to_degrees().rem_euclid(360.0));
        }
        az.sort_by(|x, y| x.total_cmp(y));
        // widest gap between neighbours (cyclically)
        let (mut gap, mut after) = (az[0] + 360.0 - az[az.len() - 1], 0usize);
        for i in 1..az.len() {
            if az[i] - az[i - 1] > gap {
                gap = az[i] - az[i - 1];
                after = i;
            }
        }
        let start = az[after];
        let end = if after == 0 { az[az.len() - 1] } else { az[after - 1] + 360.0 };
        let full = gap < FULL_CIRCLE_GAP_DEG;
        let minmax = |v: &[f32]| (v.iter().copied().fold(f32::INFINITY, f32::min), v.iter().copied().fold(f32::NEG_INFINITY, f32::max));
        let (d0, d1) = minmax(&dist);
        let (e0, e1) = minmax(&elev);
        Some(CameraRange {
            centre: centre.to_array(),
            distance: [d0, median(dist), d1],
            elevation_deg: [e0, median(elev), e1],
            azimuth_deg: if full { [0.0, 360.0] } else { [start, end] },
            full,
            fov_x: median(cameras.iter().map(|c| c.intrinsics.fov_x()).collect()),
            cameras: cameras.len(),
        })
    }

    /// `orbit.views` cameras at the median distance and elevation (or `elevation_deg` when
    /// given), over the azimuth arc (both ends included; evenly round a full circle), looking at
    /// the centre, with `orbit`'s image size and field of view.
    pub fn orbit_cameras(&self, orbit: &Orbit, elevation_deg: Option<f32>) -> Vec<Camera> {
        let k = crate::camera::Intrinsics::from_fov_x(orbit.width, orbit.height, orbit.fov_x);
        let c = Vec3::from(self.centre);
        let (a, b) = horizontal_axes(orbit.up);
        let up = orbit.up.vector();
        let el = elevation_deg.unwrap_or(self.elevation_deg[1]).to_radians();
        let n = orbit.views.max(1);
        (0..n)
            .map(|i| {
                let [a0, a1] = self.azimuth_deg;
                let f = if self.full { i as f32 / n as f32 } else if n == 1 { 0.5 } else { i as f32 / (n - 1) as f32 };
                let az = (a0 + (a1 - a0) * f).to_radians();
                let dir = el.cos() * (az.cos() * a + az.sin() * b) + el.sin() * up;
                Camera::look_at(k, c + self.distance[1] * dir, c, up)
            })
            .collect()
    }
}

/// The orbit of `render --orbit`: following `range` when the training cameras are known (at
/// `elevation_deg` when given, else their median elevation), else round `scene_box`
/// ([`Orbit::cameras`], at `orbit.elevation_deg`).
pub fn orbit_cameras(orbit: &Orbit, scene_box: Aabb, range: Option<&CameraRange>, elevation_deg: Option<f32>) -> Vec<Camera> {
    match range {
        Some(r) => r.orbit_cameras(orbit, elevation_deg),
        None => orbit.cameras(scene_box),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;

    fn at(az_deg: f32, el_deg: f32, r: f32) -> Camera {
        let (az, el) = (az_deg.to_radians(), el_deg.to_radians());
        let eye = r * Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
        Camera::look_at(Intrinsics::from_fov_x(10, 10, 0.7), eye, Vec3::ZERO, Vec3::Z)
    }

    #[test]
    fn an_arc_of_cameras_gives_an_orbit_on_that_arc() {
        // the room's rig: azimuth 10..80, elevation 10..40, across the 0/360 seam too
        for shift in [0.0, 330.0] {
            let cams: Vec<Camera> = (0..12).map(|i| at(shift + 10.0 + 70.0 * i as f32 / 11.0, 10.0 + 30.0 * (i % 4) as f32 / 3.0, 3.0 + 0.1 * i as f32)).collect();
            let r = CameraRange::of(&cams, Vec3::ZERO, UpAxis::Z).unwrap();
            assert!(!r.full);
            assert!((r.azimuth_deg[0] - (shift + 10.0).rem_euclid(360.0)).abs() < 1e-3, "{r:?}");
            assert!((r.azimuth_deg[1] - r.azimuth_deg[0] - 70.0).abs() < 1e-3, "{r:?}");
            assert!((r.elevation_deg[0] - 10.0).abs() < 1e-3 && (r.elevation_deg[2] - 40.0).abs() < 1e-3);
            assert!((r.distance[0] - 3.0).abs() < 1e-4 && (r.distance[2] - 4.1).abs() < 1e-4);
            let o = Orbit { views: 5, ..Orbit::default() };
            let orbit = r.orbit_cameras(&o, None);
            for (i, c) in orbit.iter().enumerate() {
                let d = c.centre().normalize();
                let az = d.y.atan2(d.x).to_degrees().rem_euclid(360.0);
                let want = (r.azimuth_deg[0] + 70.0 * i as f32 / 4.0).rem_euclid(360.0);
                assert!((az - want).abs() < 1e-2, "view {i}: azimuth {az} want {want}");
                assert!((c.centre().length() - r.distance[1]).abs() < 1e-4);
                let (u, v, _) = c.project(Vec3::ZERO);
                assert!((u - 100.0).abs() < 1e-3 && (v - 100.0).abs() < 1e-3);
                let el = d.z.asin().to_degrees();
                assert!((el - r.elevation_deg[1]).abs() < 1e-2, "view {i}: elevation {el}, the median {}", r.elevation_deg[1]);
            }
            // an elevation the user gives replaces the median, on the same arc and distance
            for c in r.orbit_cameras(&o, Some(55.0)) {
                let d = c.centre().normalize();
                assert!((d.z.asin().to_degrees() - 55.0).abs() < 1e-2);
                assert!((c.centre().length() - r.distance[1]).abs() < 1e-4);
            }
        }
        // all round: the full circle
        let ring: Vec<Camera> = (0..16).map(|i| at(22.5 * i as f32, 30.0, 4.0)).collect();
        assert!(CameraRange::of(&ring, Vec3::ZERO, UpAxis::Z).unwrap().full);
    }
}
