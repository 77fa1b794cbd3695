//! Camera conventions checked on third-party data (Mitsuba 3 renders in ../shared/data/spheres).

mod common;

use cnerf::dataset::{load, LoadOptions, Split};
use glam::Vec3;

fn spheres() -> Vec<(Vec3, f32)> {
    vec![(Vec3::new(0.45, -0.35, -0.05), 0.42), (Vec3::new(-0.5, -0.25, 0.1), 0.38), (Vec3::new(0.0, 0.5, 0.05), 0.34)]
}

fn ray_hits_sphere(o: Vec3, d: Vec3, c: Vec3, r: f32) -> bool {
    let oc = o - c;
    let b = oc.dot(d);
    let disc = b * b - (oc.length_squared() - r * r);
    disc >= 0.0 && -b + disc.sqrt() > 0.0
}

#[test]
fn sphere_centres_project_onto_opaque_pixels_and_background_rays_miss() {
    let Some(dir) = common::shared_dataset("spheres") else { return };
    let ds = load(&dir, &LoadOptions { splits: vec![Split::Train], ..Default::default() }).unwrap();
    assert_eq!(ds.train.len(), 100);
    let mut background_rays = 0;
    for f in &ds.train {
        let k = f.camera.intrinsics;
        for (c, _) in spheres() {
            let (u, v, depth) = f.camera.project(c);
            assert!(depth > 0.0);
            let (i, j) = (u.floor() as usize, v.floor() as usize);
            assert!(i < k.width && j < k.height, "{}: centre off image", f.file.display());
            let a = f.image.pixels[j * k.width + i][3];
            // A centre may sit behind another sphere, but it is always covered by some sphere.
            assert_eq!(a, 1.0, "{}: centre {c} -> pixel ({i},{j}) alpha {a}", f.file.display());
        }
        for j in (0..k.height).step_by(3) {
            for i in (0..k.width).step_by(3) {
                if f.image.pixels[j * k.width + i][3] == 0.0 {
                    let r = f.camera.pixel_ray(i, j);
                    background_rays += 1;
                    for (c, rad) in spheres() {
                        assert!(!ray_hits_sphere(r.origin, r.dir, c, rad), "{}: pixel ({i},{j}) has alpha 0 but hits {c}", f.file.display());
                    }
                }
            }
        }
    }
    assert!(background_rays > 100_000, "{background_rays}");
}
