//! What no camera saw: a trained volume's density is constrained only where the training cameras
//! look, so surfaces they cannot see (walls inside objects that the outer shell hides, whose
//! density the photos never constrain) are guesses. [`seen_vertices`] tests each vertex against
//! the rendered depth of every camera; [`keep_seen`] drops the triangles none of whose vertices
//! was seen.

use super::marching::Surface;
use crate::camera::Camera;
use glam::Vec3;

/// One camera's rendered depth: `z[j * width + i]`, camera z-depth (`+inf` where the pixel saw
/// nothing), as [`crate::render::image::RenderOutputs::z`].
#[derive(Clone, Debug)]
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
        if !(z > 0.0) || !(u >= 0.0 && v >= 0.0 && u < k.width as f32 && v < k.height as f32) {
            return false;
        }
        z <= self.z[v as usize * k.width + u as usize] + tolerance
    }
}

/// Depth maps are rendered at most this wide (cameras downscaled by an integer factor).
const DEPTH_WIDTH_MAX: usize = 400;

/// Each camera's rendered depth of `volume` (downscaled to at most [`DEPTH_WIDTH_MAX`] pixels wide).
pub fn render_depth_views(cameras: &[Camera], volume: &crate::volume::GridView<'_, f32>, weights: &crate::renderer::mlp::Weights<f32>) -> Vec<DepthView> {
    let occupancy = crate::render::load::render_occupancy(volume, weights);
    cameras
        .iter()
        .map(|c| {
            let camera = Camera { intrinsics: c.intrinsics.downscaled(c.intrinsics.width.div_ceil(DEPTH_WIDTH_MAX).max(1)), ..*c };
            let z = crate::render::image::render_image(&camera, weights, volume, &occupancy, &crate::render::RenderOptions::default()).z;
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
}
