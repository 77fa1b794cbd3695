//! Closed-form checks of the reference SDF renderer.

use cnerf::camera::{Camera, Intrinsics, Ray};
use cnerf::scene::{load_scene_str, render_view, LoadedScene, Tracer};
use glam::{Quat, Vec3};
use std::path::Path;

fn scene(text: &str) -> LoadedScene {
    load_scene_str(text, Path::new("inline.ron")).expect("scene parses")
}

/// One object at the origin, light from `to_light`, no shadows, ambient 0.2.
fn single(shape: &str, placement: &str, material: &str, to_light: Vec3) -> LoadedScene {
    scene(&format!(
        "Scene(name: \"t\", light: (to_light: ({}, {}, {}), color: (1.0, 1.0, 1.0), intensity: 1.0, ambient: (0.2, 0.2, 0.2), shadows: false),
               objects: [(shape: {shape}, placement: {placement}, material: {material})])",
        to_light.x, to_light.y, to_light.z
    ))
}

/// Odd resolution so the centre pixel's centre lies exactly on the optical axis.
fn camera(eye: Vec3, up: Vec3, n: usize, fov: f32) -> Camera {
    Camera::look_at(Intrinsics::from_fov_x(n, n, fov), eye, Vec3::ZERO, up)
}

#[test]
fn sphere_silhouette_radius_matches_closed_form() {
    let (d, r) = (3.0f32, 0.5f32);
    let s = single(&format!("Sphere(radius: {r})"), "()", "(albedo: Solid(0.5, 0.5, 0.5))", Vec3::X);
    let cam = camera(Vec3::new(d, 0.0, 0.0), Vec3::Z, 101, 0.6);
    let frame = render_view(&s, &cam, 8);
    let f = cam.intrinsics.fx;
    let rho = f * r / (d * d - r * r).sqrt();
    // Coverage along the centre row integrates the silhouette chord through the axis: 2 rho.
    let row = 50 * 101;
    let width: f32 = (0..101).map(|i| frame.rgba.pixels[row + i][3]).sum();
    assert!((width - 2.0 * rho).abs() < 0.25, "chord {width} px vs 2 rho = {}", 2.0 * rho);
    // And every pixel whose centre is more than a pixel outside the disk is empty, inside is full.
    for j in 0..101 {
        for i in 0..101 {
            let rr = ((i as f32 + 0.5 - 50.5).powi(2) + (j as f32 + 0.5 - 50.5).powi(2)).sqrt();
            let a = frame.rgba.pixels[j * 101 + i][3];
            if rr > rho + 1.0 {
                assert_eq!(a, 0.0, "({i},{j})");
                assert_eq!(frame.depth[j * 101 + i], f32::INFINITY);
            } else if rr < rho - 1.0 {
                assert_eq!(a, 1.0, "({i},{j})");
            }
        }
    }
}

#[test]
fn sphere_centre_depth_and_lambert_shading_closed_form() {
    let (d, r) = (3.0f32, 0.5f32);
    let albedo = Vec3::new(0.5, 0.25, 0.125);
    // Light from the camera: at the centre pixel n.l = 1.
    let s = single(&format!("Sphere(radius: {r})"), "(translate: (0.0, 0.0, 0.0))", "(albedo: Solid(0.5, 0.25, 0.125))", Vec3::X);
    let cam = camera(Vec3::new(d, 0.0, 0.0), Vec3::Z, 101, 0.6);
    let frame = render_view(&s, &cam, 1);
    let c = 50 * 101 + 50;
    assert!((frame.depth[c] - (d - r)).abs() < 1e-3, "depth {}", frame.depth[c]);
    let px = frame.rgba.pixels[c];
    let want = albedo * (0.2 + 1.0);
    for k in 0..3 {
        assert!((px[k] - want[k]).abs() < 1e-3, "channel {k}: {} vs {}", px[k], want[k]);
    }
    assert_eq!(px[3], 1.0);
    // Off-centre pixels: analytic ray-sphere hit, n = p / r, colour = albedo (0.2 + max(n.l, 0)).
    for (i, j) in [(60usize, 40usize), (35, 55), (50, 70)] {
        let ray = cam.pixel_ray(i, j);
        let b = ray.origin.dot(ray.dir);
        let disc = b * b - (ray.origin.length_squared() - r * r);
        assert!(disc > 0.0);
        let t = -b - disc.sqrt();
        let n = (ray.origin + ray.dir * t) / r;
        let want = albedo * (0.2 + n.dot(Vec3::X).max(0.0));
        let got = frame.rgba.pixels[j * 101 + i];
        for k in 0..3 {
            assert!((got[k] - want[k]).abs() < 2e-3, "({i},{j}) channel {k}: {} vs {}", got[k], want[k]);
        }
        assert!((frame.depth[j * 101 + i] - t * ray.z_per_t).abs() < 1e-3);
    }
}

#[test]
fn specular_peak_on_sphere_centre() {
    let s = single("Sphere(radius: 0.5)", "()", "(albedo: Solid(0.4, 0.4, 0.4), specular: (strength: 0.3, exponent: 16.0))", Vec3::X);
    let cam = camera(Vec3::new(3.0, 0.0, 0.0), Vec3::Z, 101, 0.6);
    let px = render_view(&s, &cam, 1).rgba.pixels[50 * 101 + 50];
    // n = l = view: 0.4 * (0.2 + 1) + 0.3 * 1^16
    assert!((px[0] - (0.4 * 1.2 + 0.3)).abs() < 1e-3, "{}", px[0]);
}

#[test]
fn box_centre_depth() {
    // Camera on +Z looking down; box top face at z = 0.2 + 0.5.
    let s = single("Box(half_extents: (0.3, 0.4, 0.5))", "(translate: (0.0, 0.0, 0.2), rotate: (axis: (0.0, 0.0, 1.0), degrees: 30.0))", "(albedo: Solid(1.0, 1.0, 1.0))", Vec3::Z);
    let cam = camera(Vec3::new(0.0, 0.0, 3.0), Vec3::Y, 101, 0.6);
    let frame = render_view(&s, &cam, 1);
    let c = 50 * 101 + 50;
    assert!((frame.depth[c] - (3.0 - 0.7)).abs() < 1e-3, "{}", frame.depth[c]);
    // Flat top facing the light: n.l = 1.
    assert!((frame.rgba.pixels[c][0] - 1.2).abs() < 1e-3);
    // Box corner at depth: a ray through the rotated box edge region is still a plane hit at 2.3.
    let ray = cam.ray_at(50.5 + 10.0, 50.5 + 5.0);
    let t = Tracer::new(&s).trace(&ray, &mut Vec::new()).expect("hit");
    assert!((t.t * ray.z_per_t - 2.3).abs() < 1e-3);
}

#[test]
fn checker_texture_is_evaluated_in_object_space() {
    // Sphere of radius 1 scaled by 0.5 and rotated 90 degrees about Z; checker cells of 0.25 object units.
    let s = single(
        "Sphere(radius: 1.0)",
        "(rotate: (axis: (0.0, 0.0, 1.0), degrees: 90.0), scale: 0.5)",
        "(albedo: Checker(a: (1.0, 1.0, 1.0), b: (0.0, 0.5, 0.0), scale: 0.25))",
        Vec3::X,
    );
    let cam = camera(Vec3::new(3.0, 0.0, 0.0), Vec3::Z, 101, 0.6);
    let frame = render_view(&s, &cam, 1);
    let rot = Quat::from_rotation_z(90f32.to_radians());
    let mut checked = 0;
    for j in (20..80).step_by(3) {
        for i in (20..80).step_by(3) {
            let ray: Ray = cam.pixel_ray(i, j);
            let b = ray.origin.dot(ray.dir);
            let disc = b * b - (ray.origin.length_squared() - 0.25);
            if disc <= 0.0 {
                continue;
            }
            let p = ray.origin + ray.dir * (-b - disc.sqrt());
            let q = rot.inverse() * p / 0.5;
            let cell = (q / 0.25).floor();
            let frac = q / 0.25 - cell;
            if frac.min_element() < 0.02 || frac.max_element() > 0.98 {
                continue; // too close to a cell boundary for the hit tolerance
            }
            let even = (cell.x as i32 + cell.y as i32 + cell.z as i32).rem_euclid(2) == 0;
            let n = p / 0.5;
            let shade = 0.2 + n.dot(Vec3::X).max(0.0);
            let want = if even { Vec3::ONE * shade } else { Vec3::new(0.0, 0.5, 0.0) * shade };
            let got = frame.rgba.pixels[j * 101 + i];
            assert!((Vec3::new(got[0], got[1], got[2]) - want).abs().max_element() < 3e-3, "({i},{j}) {got:?} vs {want}");
            checked += 1;
        }
    }
    assert!(checked > 100, "only {checked} pixels checked");
}

#[test]
fn hard_shadow_under_a_sphere() {
    let s = scene(
        "Scene(name: \"shadow\", light: (to_light: (0.0, 0.0, 1.0), color: (1.0, 1.0, 1.0), intensity: 1.0, ambient: (0.2, 0.2, 0.2), shadows: true),
            objects: [
              (shape: Box(half_extents: (0.9, 0.9, 0.05)), placement: (translate: (0.0, 0.0, -0.55)), material: (albedo: Solid(0.5, 0.5, 0.5))),
              (shape: Sphere(radius: 0.3), material: (albedo: Solid(1.0, 0.0, 0.0))),
            ])",
    );
    let cam = camera(Vec3::new(2.0, 0.0, 1.0), Vec3::Z, 101, 0.9);
    let tracer = Tracer::new(&s);
    let mut scratch = Vec::new();
    for (p, want) in [(Vec3::new(0.0, 0.0, -0.5), 0.5 * 0.2), (Vec3::new(0.6, 0.6, -0.5), 0.5 * 1.2)] {
        let (u, v, _) = cam.project(p);
        let ray = cam.ray_at(u, v);
        let hit = tracer.trace(&ray, &mut scratch).expect("floor hit");
        assert!((hit.p_in_world - p).length() < 1e-3, "{}", hit.p_in_world);
        let c = tracer.shade_hit(&ray, &hit, &mut scratch);
        assert!((c.x - want).abs() < 1e-4, "{p}: {c} vs {want}");
    }
}

#[test]
fn rays_missing_the_box_or_pointing_away_are_empty() {
    let s = single("Sphere(radius: 0.5)", "()", "(albedo: Solid(1.0, 1.0, 1.0))", Vec3::X);
    let tracer = Tracer::new(&s);
    let away = Ray { origin: Vec3::new(3.0, 0.0, 0.0), dir: Vec3::X, z_per_t: 1.0 };
    assert!(tracer.trace(&away, &mut Vec::new()).is_none());
    let parallel = Ray { origin: Vec3::new(3.0, 0.0, 0.7), dir: Vec3::NEG_X, z_per_t: 1.0 };
    assert!(tracer.trace(&parallel, &mut Vec::new()).is_none());
}
