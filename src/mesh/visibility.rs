//! What no camera saw: a trained volume's density is constrained only where the training cameras
//! look, so surfaces they cannot see (walls inside objects that the outer shell hides, whose
//! density the photos never constrain) are guesses. [`seen_vertices`] tests each vertex against
//! each camera's depth of the first crossing of the mesh's level ([`first_crossing_views`]; or the
//! rendered depth, [`render_depth_views`]); [`keep_seen`] drops the triangles none of whose
//! vertices was seen.

use super::marching::{ScalarGrid, Surface};
use crate::camera::Camera;
use glam::Vec3;

/// One camera's rendered depth: `z[j * width + i]`, camera z-depth (`+inf` where the pixel saw
/// nothing), as [`crate::render::image::RenderOutputs::z`].
#[derive(Clone, Debug, PartialEq)]
pub struct DepthView {
    pub camera: Camera,
    pub z: Vec<f32>,
}

impl DepthView {
    /// Whether `p` (world) is seen: it lies in front of the camera, projects into the image, and
    /// its z-depth is at most `tolerance` (world units) behind the rendered depth of its pixel
    /// (`+inf` past a silhouette, so the rim counts as seen). Testing the pixel's 4 neighbours too
    /// kept the toy's hidden inner walls: from some camera nearly every point lies within a pixel
    /// of a silhouette.
    pub fn sees(&self, p: Vec3, tolerance: f32) -> bool {
        let k = self.camera.intrinsics;
        let (u, v, z) = self.camera.project(p);
        if !(z > 0.0 && u >= 0.0 && v >= 0.0 && u < k.width as f32 && v < k.height as f32) {
            return false;
        }
        z <= self.z[v as usize * k.width + u as usize] + tolerance
    }
}

/// Depth maps are rendered at most this wide (cameras downscaled by an integer factor).
const DEPTH_WIDTH_MAX: usize = 400;

/// `c` downscaled by an integer factor to at most [`DEPTH_WIDTH_MAX`] pixels wide.
fn depth_camera(c: &Camera) -> Camera {
    Camera { intrinsics: c.intrinsics.downscaled(c.intrinsics.width.div_ceil(DEPTH_WIDTH_MAX).max(1)), ..*c }
}

/// Each camera's rendered depth of `volume` (downscaled to at most [`DEPTH_WIDTH_MAX`] pixels wide).
pub fn render_depth_views(cameras: &[Camera], volume: &crate::volume::GridView<'_, f32>, weights: &crate::renderer::mlp::Weights<f32>) -> Vec<DepthView> {
    let occupancy = crate::render::load::render_occupancy(volume, weights);
    cameras
        .iter()
        .map(|c| {
            let camera = depth_camera(c);
            let z = crate::render::image::render_image(&camera, weights, volume, &occupancy, &crate::render::RenderOptions::default()).z;
            DepthView { camera, z }
        })
        .collect()
}

/// Camera z-depth where `ray` first reaches `level` in `field` (`+inf`: never): marched in steps of
/// a quarter of the field's spacing, the crossing placed by linear interpolation between the last
/// sample below and the first at or above the level.
fn first_crossing_z(field: &ScalarGrid, level: f32, ray: &crate::camera::Ray) -> f32 {
    let lo = field.origin;
    let hi = field.origin + field.spacing * Vec3::new((field.n[0] - 1) as f32, (field.n[1] - 1) as f32, (field.n[2] - 1) as f32);
    let Some((t0, t1)) = crate::math::ray_box::ray_box_interval(ray.origin.to_array(), ray.dir.to_array(), lo.to_array(), hi.to_array(), 0.0) else { return f32::INFINITY };
    let dt = 0.25 * field.spacing.min_element();
    let (mut t, mut prev) = (t0, field.sample(ray.origin + ray.dir * t0));
    if prev >= level {
        return t0 * ray.z_per_t;
    }
    while t < t1 {
        let tn = (t + dt).min(t1);
        let v = field.sample(ray.origin + ray.dir * tn);
        if v >= level {
            let f = ((level - prev) / (v - prev)).clamp(0.0, 1.0);
            return (t + f * (tn - t)) * ray.z_per_t;
        }
        (t, prev) = (tn, v);
    }
    f32::INFINITY
}

/// Each camera's depth of the first crossing of `level` in `field` (the scalar field a mesh is the
/// level set of) along its pixel-centre rays, downscaled like [`render_depth_views`]. Unlike the
/// rendered (expected) depth, which a soft density drags deep into an object, the first crossing
/// is the surface the mesh itself shows that camera, so a wall behind it is never seen.
pub fn first_crossing_views(cameras: &[Camera], field: &ScalarGrid, level: f32) -> Vec<DepthView> {
    use rayon::prelude::*;
    cameras
        .iter()
        .map(|c| {
            let camera = depth_camera(c);
            let (w, h) = (camera.intrinsics.width, camera.intrinsics.height);
            let z = (0..w * h).into_par_iter().map(|k| first_crossing_z(field, level, &camera.pixel_ray(k % w, k / w))).collect();
            DepthView { camera, z }
        })
        .collect()
}

/// Per vertex: whether any of `views` sees it ([`DepthView::sees`]).
pub fn seen_vertices(positions: &[Vec3], views: &[DepthView], tolerance: f32) -> Vec<bool> {
    use rayon::prelude::*;
    positions.par_iter().map(|&p| views.iter().any(|v| v.sees(p, tolerance))).collect()
}

/// Keep the triangles with at least one seen vertex (and the vertices they use, reindexed);
/// returns how many triangles were dropped.
pub fn keep_seen(s: &mut Surface, seen: &[bool]) -> usize {
    let before = s.triangles.len();
    s.keep_triangles(|t| t.iter().any(|&v| seen[v as usize]));
    before - s.triangles.len()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;

    #[test]
    fn a_point_behind_the_rendered_surface_is_unseen_and_one_in_front_is_seen() {
        // a camera at z = 3 looking down -z at a wall rendered at depth 3 (the plane z = 0)
        let k = Intrinsics::from_fov_x(16, 16, 0.8);
        let camera = Camera::look_at(k, Vec3::new(0.0, 0.0, 3.0), Vec3::ZERO, Vec3::Y);
        let view = DepthView { camera, z: vec![3.0; 256] };
        assert!(view.sees(Vec3::new(0.1, 0.0, 0.05), 0.1), "on the wall");
        assert!(view.sees(Vec3::new(0.1, 0.0, 1.0), 0.1), "in front of the wall");
        assert!(!view.sees(Vec3::new(0.1, 0.0, -0.5), 0.1), "behind the wall");
        assert!(!view.sees(Vec3::new(0.0, 0.0, 4.0), 0.1), "behind the camera");
        assert!(!view.sees(Vec3::new(50.0, 0.0, 0.0), 0.1), "outside the image");
        // a surface of two triangles, one of them wholly behind the wall
        let mut s = Surface { positions: vec![Vec3::new(0.0, 0.0, 0.0), Vec3::new(0.1, 0.0, 0.0), Vec3::new(0.0, 0.1, 0.0), Vec3::new(0.0, 0.0, -1.0), Vec3::new(0.1, 0.0, -1.0), Vec3::new(0.0, 0.1, -1.0)], triangles: vec![[0, 1, 2], [3, 4, 5]] };
        let seen = seen_vertices(&s.positions, &[view], 0.1);
        assert_eq!(seen, [true, true, true, false, false, false]);
        assert_eq!(keep_seen(&mut s, &seen), 1);
        assert_eq!((s.triangles.len(), s.positions.len()), (1, 3));
    }

    /// A field with two walls (a soft front one and a dense one behind it): the first crossing of
    /// the level is the front wall's, placed between samples by interpolation, so a point on the
    /// back wall is unseen; a level nothing reaches gives `+inf`.
    #[test]
    fn first_crossing_stops_at_the_front_wall() {
        let n = [21, 21, 41];
        let spacing = Vec3::splat(0.05);
        let origin = Vec3::new(-0.5, -0.5, -1.0);
        let mut g = ScalarGrid { n, origin, spacing, values: vec![0.0; n[0] * n[1] * n[2]] };
        for z in 0..n[2] {
            let wz = origin.z + z as f32 * spacing.z;
            // density 2 over z in [0.2, 0.3] (front), 50 over z in [-0.3, -0.2] (back)
            let v = if (0.2..=0.3).contains(&wz) { 2.0 } else if (-0.3..=-0.2).contains(&wz) { 50.0 } else { 0.0 };
            for y in 0..n[1] {
                for x in 0..n[0] {
                    let i = g.index(x, y, z);
                    g.values[i] = v;
                }
            }
        }
        let k = Intrinsics::from_fov_x(8, 8, 0.3);
        let camera = Camera::look_at(k, Vec3::new(0.0, 0.0, 3.0), Vec3::ZERO, Vec3::Y);
        let views = first_crossing_views(&[camera], &g, 1.0);
        let z = views[0].z[4 * 8 + 4];
        // the front wall's samples jump from 2 to 0 above its top sample: level 1 halfway up
        let top = (0..n[2]).filter(|&z| g.values[g.index(10, 10, z)] == 2.0).max().unwrap();
        let expect = 3.0 - (origin.z + (top as f32 + 0.5) * spacing.z);
        assert!((z - expect).abs() < 0.02, "first crossing at camera depth {z}, expected about {expect}");
        assert!(views[0].sees(Vec3::new(0.0, 0.0, 0.3), 0.05) && !views[0].sees(Vec3::new(0.0, 0.0, -0.2), 0.05));
        let none = first_crossing_views(&[camera], &g, 100.0);
        assert!(none[0].z.iter().all(|z| z.is_infinite()));
    }
}
