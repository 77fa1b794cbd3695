//! Exact-answer tests of the opaque, capture-like scene options: sky, ground, opaque PNGs, exposure
//! factors, pose noise and the RON field checks.

use super::capture::apply_factors;
use super::load::{load_scene_str, LoadedScene};
use super::rig::Split;
use super::trace::{Hit, Surface, Tracer};
use crate::camera::{Camera, Intrinsics, Ray};
use crate::io::png_io::{encode_srgb8_rgb, read_png_alpha};
use crate::math::srgb::{linear_to_srgb, srgb_to_linear};
use glam::{Mat3, Vec3};
use std::path::Path;

const SKY: &str = "environment: Environment(sky: Gradient(horizon: (0.8, 0.7, 0.6), zenith: (0.1, 0.3, 0.9))),";
const GROUND: &str = "ground: Ground(height: -0.9, material: (albedo: Checker(a: (0.9, 0.9, 0.9), b: (0.1, 0.2, 0.1), scale: 0.25))),";

/// A scene with one small sphere in a far corner of the box, ambient 0.2, light towards (0.4, 0.3, 1).
fn scene(extra: &str, dataset: &str) -> LoadedScene {
    let text = format!(
        r#"Scene(name: "t", light: (to_light: (0.4, 0.3, 1.0), ambient: (0.2, 0.2, 0.2), shadows: true),
        dataset: (placing: Hemisphere(up: Z, min_elevation_deg: 20.0), radius: 4.0, width: 16, height: 12, train: 6, val: 2, test: 2, spp: 1, seed: 3, {dataset}),
        {extra}
        objects: [(shape: Sphere(radius: 0.3), placement: (translate: (0.1, 0.0, -0.55)), material: (albedo: Solid(0.7, 0.2, 0.2)))])"#
    );
    load_scene_str(&text, Path::new("t.ron")).unwrap()
}

fn srgb8(c: f32) -> u8 {
    (linear_to_srgb(c) * 255.0).round() as u8
}

#[test]
fn a_ray_straight_up_sees_the_zenith_and_a_level_ray_the_horizon() {
    let s = scene(&format!("{SKY}{GROUND}"), "");
    let t = Tracer::new(&s);
    let k = Intrinsics::from_fov_x(3, 3, 0.5);
    let eye = Vec3::new(3.0, 3.0, 0.0);
    let up = Camera::look_at(k, eye, eye + Vec3::Z, Vec3::Z);
    let img = t.render(&up, 1);
    assert_eq!(img.rgba.pixels[4][3], 1.0);
    assert_eq!(&encode_srgb8_rgb(&img.rgba)[12..15], &[srgb8(0.1), srgb8(0.3), srgb8(0.9)]);
    assert_eq!(img.depth[4], f32::INFINITY);
    let level = Camera::look_at(k, eye, eye + Vec3::X, Vec3::Z);
    let img = t.render(&level, 1);
    assert_eq!(&encode_srgb8_rgb(&img.rgba)[12..15], &[srgb8(0.8), srgb8(0.7), srgb8(0.6)]);
    // the row above sees sky between horizon and zenith, the row below the ground
    let above = level.pixel_ray(1, 0).dir;
    let expect = Vec3::new(0.8, 0.7, 0.6) * (1.0 - above.z) + Vec3::new(0.1, 0.3, 0.9) * above.z;
    assert!((Vec3::from_slice(&img.rgba.pixels[1][..3]) - expect).length() < 1e-6);
    assert!(img.depth[7].is_finite() && img.depth[1].is_infinite());
}

#[test]
fn ground_pixels_match_the_closed_form_plane_hit_and_checker() {
    let s = scene(GROUND, "");
    let t = Tracer::new(&s);
    let eye = Vec3::new(1.37, -1.21, 2.0);
    let cam = Camera::look_at(Intrinsics::from_fov_x(40, 30, 0.3), eye, Vec3::new(1.37, -1.21, -0.9), Vec3::Z);
    let img = t.render(&cam, 1);
    let l = Vec3::new(0.4, 0.3, 1.0).normalize();
    let (mut checked, mut colours) = (0, std::collections::HashSet::new());
    for j in 0..30 {
        for i in 0..40 {
            let r = cam.pixel_ray(i, j);
            let tt = (-0.9 - r.origin.z) / r.dir.z;
            let p = r.origin + r.dir * tt;
            let (cx, cy) = (p.x / 0.25, p.y / 0.25);
            if (cx - cx.round()).abs() < 1e-3 || (cy - cy.round()).abs() < 1e-3 {
                continue;
            }
            let even = (cx.floor() as i64 + cy.floor() as i64).rem_euclid(2) == 0;
            let albedo = if even { Vec3::splat(0.9) } else { Vec3::new(0.1, 0.2, 0.1) };
            let expect = albedo * (0.2 + l.z);
            let px = img.rgba.pixels[j * 40 + i];
            assert!((Vec3::from_slice(&px[..3]) - expect).length() < 1e-5, "pixel ({i}, {j}): {px:?} vs {expect}");
            assert_eq!(px[3], 1.0);
            assert!((img.depth[j * 40 + i] - tt * r.z_per_t).abs() < 1e-4);
            colours.insert(even);
            checked += 1;
        }
    }
    assert!(checked > 1000 && colours.len() == 2, "{checked} {colours:?}");
}

#[test]
fn objects_shadow_the_ground() {
    let s = scene(GROUND, "");
    let t = Tracer::new(&s);
    let l = Vec3::new(0.4, 0.3, 1.0).normalize();
    // The sphere centre (0.1, 0, -0.55) casts its shadow centre onto the plane at c - l * (0.35 / l.z).
    let under = Vec3::new(0.1, 0.0, -0.55) - l * (0.35 / l.z);
    let ray = Ray { origin: under + Vec3::new(0.0, -3.0, 4.0), dir: Vec3::new(0.0, 0.6, -0.8), z_per_t: 1.0 };
    let hit = |p: Vec3| Hit { t: 5.0, surface: Surface::Ground, p_in_world: p };
    let mut scratch = Vec::new();
    let shaded = t.shade_hit(&ray, &hit(under), &mut scratch);
    let albedo = super::env::GroundPlane::new(s.ground.unwrap(), super::desc::Axis::Z).albedo(under);
    assert!((shaded - albedo * 0.2).length() < 1e-6, "{shaded}");
    let lit = under + Vec3::new(0.0, 0.8, 0.0);
    let albedo = super::env::GroundPlane::new(s.ground.unwrap(), super::desc::Axis::Z).albedo(lit);
    assert!((t.shade_hit(&ray, &hit(lit), &mut scratch) - albedo * (0.2 + l.z)).length() < 1e-6);
}

fn synth(s: &LoadedScene) -> (tempfile::TempDir, serde_json::Value) {
    let d = tempfile::tempdir().unwrap();
    super::synthesize(s, &s.rig, d.path()).unwrap();
    let info = serde_json::from_slice(&std::fs::read(d.path().join("scene_info.json")).unwrap()).unwrap();
    (d, info)
}

#[test]
fn with_an_environment_pngs_are_opaque_rgb_and_scene_info_says_so() {
    let s = scene(&format!("{SKY}{GROUND}"), "");
    let (d, info) = synth(&s);
    for split in ["train", "val", "test"] {
        let p = d.path().join(format!("{split}/r_0.png"));
        assert_eq!(image::open(&p).unwrap().color(), image::ColorType::Rgb8);
        assert!(!read_png_alpha(&p).unwrap().1);
    }
    assert_eq!(info["opaque"], true);
    assert_eq!(info["background"], "environment");
    assert_eq!(info["aabb"], serde_json::json!([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]));
    assert_eq!(info["ground"]["height"], -0.9);
    // without one: RGBA and no new keys (the format of today)
    let (d, info) = synth(&scene("", ""));
    assert_eq!(image::open(d.path().join("train/r_0.png")).unwrap().color(), image::ColorType::Rgba8);
    let keys: Vec<&String> = info.as_object().unwrap().keys().collect();
    assert!(["opaque", "environment", "ground", "exposure", "pose_noise"].iter().all(|k| !keys.iter().any(|x| x == k)), "{keys:?}");
}

#[test]
fn exposure_multiplies_linear_radiance_by_the_recorded_factors() {
    let plain = scene(&format!("{SKY}{GROUND}"), "");
    let varied = scene(&format!("{SKY}{GROUND}"), "exposure: Exposure(gain_stops: 0.5, white_balance: 0.1)");
    let (d0, _) = synth(&plain);
    let (d1, info) = synth(&varied);
    let tracer = Tracer::new(&varied);
    let mut big_changes = 0;
    for split in Split::ALL {
        let cams = varied.rig.cameras(split);
        let recorded = info["exposure"]["per_image"][split.name()].as_array().unwrap();
        assert_eq!(recorded.len(), cams.len());
        for (i, cam) in cams.iter().enumerate() {
            let f: Vec<f32> = recorded[i]["factors"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32).collect();
            let gain = recorded[i]["gain"].as_f64().unwrap() as f32;
            assert!((0.7..=1.42).contains(&gain));
            let read = |d: &Path| image::open(d.join(format!("{}/r_{i}.png", split.name()))).unwrap().to_rgb8().into_raw();
            let (base, var) = (read(d0.path()), read(d1.path()));
            // exact: the true render times the recorded factors, then encoded
            let mut img = tracer.render(cam, 1).rgba;
            apply_factors(&mut img, [f[0], f[1], f[2]]);
            assert_eq!(encode_srgb8_rgb(&img), var, "{} {i}", split.name());
            // from the files alone: within one 8-bit level of the plain image times the factors
            for (q, (&b, &v)) in base.iter().zip(&var).enumerate() {
                let expect = srgb8(srgb_to_linear(b as f32 / 255.0) * f[q % 3]);
                assert!((expect as i32 - v as i32).abs() <= 1, "{} {i} byte {q}: {b} * {} -> {v}, expected {expect}", split.name(), f[q % 3]);
                big_changes += ((b as i32 - v as i32).abs() > 4) as usize;
            }
        }
    }
    assert!(big_changes > 100, "{big_changes}");
}

#[test]
fn recorded_train_poses_are_within_the_noise_bounds_of_the_true_ones() {
    let mut s = scene(SKY, "pose_noise: PoseNoise(rotation_deg: 2.0, translation: 0.05)");
    s.rig.train = 30;
    let (d, info) = synth(&s);
    let rows = |v: &serde_json::Value| -> [[f32; 4]; 4] { serde_json::from_value(v.clone()).unwrap() };
    let (mut max_angle, mut max_shift) = (0f32, 0f32);
    for split in Split::ALL {
        let t: serde_json::Value = serde_json::from_slice(&std::fs::read(d.path().join(format!("transforms_{}.json", split.name()))).unwrap()).unwrap();
        let frames = t["frames"].as_array().unwrap();
        let truth = info["pose_noise"]["true_transform_matrix"][split.name()].as_array().unwrap();
        let cams = s.rig.cameras(split);
        assert_eq!((frames.len(), truth.len()), (cams.len(), cams.len()));
        for (i, cam) in cams.iter().enumerate() {
            let (rec, tru) = (rows(&frames[i]["transform_matrix"]), rows(&truth[i]));
            assert_eq!(tru, super::synth::matrix_rows(cam));
            if split != Split::Train {
                assert_eq!(rec, tru);
                continue;
            }
            let m = |r: &[[f32; 4]; 4]| Mat3::from_cols_array_2d(&[[r[0][0], r[1][0], r[2][0]], [r[0][1], r[1][1], r[2][1]], [r[0][2], r[1][2], r[2][2]]]);
            let dr = m(&rec) * m(&tru).transpose();
            let angle = ((dr.x_axis.x + dr.y_axis.y + dr.z_axis.z - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
            let shift = Vec3::new(rec[0][3] - tru[0][3], rec[1][3] - tru[1][3], rec[2][3] - tru[2][3]).length();
            assert!(angle <= 2.0 + 0.02 && shift <= 0.05 + 1e-5, "{i}: {angle} deg, {shift}");
            (max_angle, max_shift) = (max_angle.max(angle), max_shift.max(shift));
        }
    }
    assert!(max_angle > 1.0 && max_shift > 0.025, "noise applied: {max_angle} deg, {max_shift}");
    // the train images are rendered from the true poses
    let img = Tracer::new(&s).render(&s.rig.cameras(Split::Train)[0], 1).rgba;
    assert_eq!(encode_srgb8_rgb(&img), image::open(d.path().join("train/r_0.png")).unwrap().to_rgb8().into_raw());
}

#[test]
fn unknown_fields_in_the_new_blocks_are_named_with_their_line() {
    let cases = [
        ("environment: Environment(sky: Gradient(horizon: (1.0, 1.0, 1.0), zenit: (0.0, 0.0, 1.0))),", "zenit"),
        ("environment: Some(sky: Gradient(horizon: (1.0, 1.0, 1.0), zenith: (0.0, 0.0, 1.0)), shel: None),", "shel"),
        ("environment: Environment(sky: Gradient(horizon: (1.0, 1.0, 1.0), zenith: (0.0, 0.0, 1.0)), shell: Stripes(azimuth_deg: 10.0, factr: 0.5)),", "factr"),
        ("ground: Ground(heigth: -0.9, material: (albedo: Solid(1.0, 1.0, 1.0))),", "heigth"),
        ("dataset: (exposure: Exposure(gain_stop: 0.5)),", "gain_stop"),
        ("dataset: (pose_noise: Some(rotation_deg: 1.0, translaton: 0.1)),", "translaton"),
    ];
    for (block, field) in cases {
        let text = format!("Scene(\n    name: \"t\",\n    {block}\n    objects: [(shape: Sphere(radius: 0.3), material: (albedo: Solid(1.0, 1.0, 1.0)))],\n)");
        let e = load_scene_str(&text, Path::new("bad.ron")).unwrap_err().to_string();
        assert!(e.starts_with("bad.ron:3:") && e.contains(&format!("`{field}`")), "{e}");
    }
}

#[test]
fn invalid_values_are_refused() {
    for (extra, dataset, what) in [
        ("ground: Ground(height: -0.9, material: (albedo: Checker(a: (1.0, 1.0, 1.0), b: (0.0, 0.0, 0.0), scale: 0.0))),", "", "ground"),
        ("environment: Environment(sky: Gradient(horizon: (1.0, -1.0, 1.0), zenith: (0.0, 0.0, 1.0))),", "", "environment.sky"),
        ("", "exposure: Exposure(gain_stops: -1.0)", "dataset.exposure"),
        ("", "pose_noise: PoseNoise(rotation_deg: 200.0, translation: 0.0)", "dataset.pose_noise"),
    ] {
        let text = format!(
            r#"Scene(name: "t", dataset: ({dataset}), {extra} objects: [(shape: Sphere(radius: 0.3), material: (albedo: Solid(1.0, 1.0, 1.0)))])"#
        );
        let e = load_scene_str(&text, Path::new("bad.ron")).unwrap_err().to_string();
        assert!(e.starts_with("bad.ron: ") && e.contains(what), "{e}");
    }
}
