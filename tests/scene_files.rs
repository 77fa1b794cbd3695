//! Scene-file parsing errors, bounds checks, composites and determinism.

use cnerf::camera::{Camera, Intrinsics};
use cnerf::scene::{load_scene, render_view, synthesize, SceneError};
use glam::Vec3;
use std::path::{Path, PathBuf};

fn scenes_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes")
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write test file");
    p
}

const GOOD: &str = "Scene(
    name: \"one\",
    objects: [
        (
            shape: Sphere(radius: 0.5),
            material: (albedo: Solid(0.5, 0.5, 0.5)),
        ),
    ],
)
";

#[test]
fn good_file_parses() {
    let d = tempfile::tempdir().unwrap();
    let s = load_scene(&write(d.path(), "good.ron", GOOD)).unwrap();
    assert_eq!(s.objects.len(), 1);
    assert_eq!(s.bounds.min, [-1.0; 3]);
    assert_eq!((s.rig.width, s.rig.height, s.rig.train, s.rig.val, s.rig.test, s.rig.spp), (100, 100, 60, 5, 10, 4));
}

#[test]
fn typo_names_file_and_line() {
    let d = tempfile::tempdir().unwrap();
    // Line 5 misspells the variant.
    let bad = GOOD.replace("Sphere(radius", "Shpere(radius");
    let e = load_scene(&write(d.path(), "typo.ron", &bad)).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, SceneError::Parse { line: 5, .. }), "{msg}");
    assert!(msg.contains("typo.ron:5:"), "{msg}");
    // A missing comma between fields on line 5 / 6.
    let bad = GOOD.replace("(radius: 0.5),", "(radius: 0.5)");
    let msg = load_scene(&write(d.path(), "comma.ron", &bad)).unwrap_err().to_string();
    assert!(msg.contains("comma.ron:6:"), "{msg}");
}

#[test]
fn unknown_field_is_an_error_with_position() {
    let d = tempfile::tempdir().unwrap();
    let bad = GOOD.replace("material: (albedo", "material: (colour: 1.0, albedo");
    let msg = load_scene(&write(d.path(), "unknown.ron", &bad)).unwrap_err().to_string();
    assert!(msg.contains("unknown.ron:6:") && msg.contains("colour"), "{msg}");
    let bad = GOOD.replace("name: \"one\",", "name: \"one\", lights: (),");
    let msg = load_scene(&write(d.path(), "unknown2.ron", &bad)).unwrap_err().to_string();
    assert!(msg.contains("unknown2.ron:2:") && msg.contains("lights"), "{msg}");
}

#[test]
fn objects_outside_the_box_and_bad_dimensions_are_rejected() {
    let d = tempfile::tempdir().unwrap();
    let bad = GOOD.replace("shape: Sphere(radius: 0.5),", "shape: Sphere(radius: 0.5), placement: (translate: (0.6, 0.0, 0.0)),");
    let e = load_scene(&write(d.path(), "out.ron", &bad)).unwrap_err();
    assert!(matches!(e, SceneError::OutsideBounds { .. }), "{e}");
    let bad = GOOD.replace("Sphere(radius: 0.5)", "Torus(major: 0.1, minor: 0.2)");
    let e = load_scene(&write(d.path(), "torus.ron", &bad)).unwrap_err();
    assert!(matches!(e, SceneError::Invalid { .. }) && e.to_string().contains("torus.ron"), "{e}");
    let bad = GOOD.replace("objects: [", "bounds: (min: (-2.0, -2.0, -2.0), max: (2.0, 2.0, 2.0)),\n    objects: [");
    assert!(load_scene(&write(d.path(), "big.ron", &bad)).is_ok());
}

#[test]
fn missing_included_file_names_it() {
    let d = tempfile::tempdir().unwrap();
    let p = write(d.path(), "c.ron", "Composite(name: \"c\", scenes: [(file: \"nothere.ron\")])");
    let msg = load_scene(&p).unwrap_err().to_string();
    assert!(msg.contains("nothere.ron"), "{msg}");
}

fn cam(eye: Vec3, target: Vec3) -> Camera {
    Camera::look_at(Intrinsics::from_fov_x(64, 64, 0.7), eye, target, Vec3::Z)
}

#[test]
fn identity_composite_renders_the_same_image() {
    let d = tempfile::tempdir().unwrap();
    let toy = scenes_dir().join("toy.ron");
    let comp = write(d.path(), "c.ron", &format!("Composite(name: \"c\", bounds: (min: (-1.0, -1.0, -1.0), max: (1.0, 1.0, 1.0)), scenes: [(file: {:?}, placement: ())])", toy.display().to_string()));
    let (a, b) = (load_scene(&toy).unwrap(), load_scene(&comp).unwrap());
    assert_eq!(a.objects.len(), b.objects.len());
    for eye in [Vec3::new(2.0, 1.0, 1.5), Vec3::new(-1.0, -2.5, 0.5)] {
        let c = cam(eye, Vec3::ZERO);
        let (fa, fb) = (render_view(&a, &c, 2), render_view(&b, &c, 2));
        assert!(fa.rgba.pixels.iter().any(|p| p[3] > 0.0));
        assert!(fa == fb, "identity composite differs from the scene");
    }
}

#[test]
fn moved_and_scaled_composite_matches_moved_camera() {
    // Placing the toy with (t, s) and viewing from t + s * e must match viewing the toy from e,
    // with depths scaled by s.
    let d = tempfile::tempdir().unwrap();
    let toy = scenes_dir().join("toy.ron");
    let comp = write(
        d.path(),
        "c.ron",
        &format!("Composite(name: \"c\", bounds: (min: (-1.0, -1.0, -1.0), max: (1.0, 1.0, 1.0)), scenes: [(file: {:?}, placement: (translate: (0.3, -0.2, 0.1), scale: 0.5))])", toy.display().to_string()),
    );
    let (a, b) = (load_scene(&toy).unwrap(), load_scene(&comp).unwrap());
    let (t, s) = (Vec3::new(0.3, -0.2, 0.1), 0.5f32);
    let e = Vec3::new(1.5, 1.2, 0.9);
    let fa = render_view(&a, &cam(e, Vec3::ZERO), 1);
    let fb = render_view(&b, &cam(t + e * s, t), 1);
    let mut mismatched = 0;
    for (k, (pa, pb)) in fa.rgba.pixels.iter().zip(&fb.rgba.pixels).enumerate() {
        if pa[3] != pb[3] {
            mismatched += 1; // a grazing silhouette sample may flip
            continue;
        }
        if pa[3] > 0.0 {
            assert!((fa.depth[k] * s - fb.depth[k]).abs() < 2e-3, "pixel {k}: {} vs {}", fa.depth[k] * s, fb.depth[k]);
        }
    }
    assert!(fa.rgba.pixels.iter().filter(|p| p[3] > 0.0).count() > 200);
    assert!(mismatched <= 4, "{mismatched} coverage mismatches");
}

fn read_all(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.strip_prefix(dir).unwrap().to_path_buf(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn same_seed_same_bytes_different_seed_different_cameras() {
    let scene = load_scene(&scenes_dir().join("tabletop.ron")).unwrap();
    let rig = cnerf::scene::RigDesc { width: 24, height: 20, train: 3, val: 1, test: 2, seed: 11, ..scene.rig };
    let d = tempfile::tempdir().unwrap();
    let (a, b, c) = (d.path().join("a"), d.path().join("b"), d.path().join("c"));
    synthesize(&scene, &rig, &a).unwrap();
    synthesize(&scene, &rig, &b).unwrap();
    synthesize(&scene, &cnerf::scene::RigDesc { seed: 12, ..rig }, &c).unwrap();
    let (fa, fb, fc) = (read_all(&a), read_all(&b), read_all(&c));
    assert_eq!(fa.len(), 3 + 1 + 2 + 2 + 4);
    assert_eq!(fa, fb);
    let ta = std::fs::read(a.join("transforms_train.json")).unwrap();
    let tc = std::fs::read(c.join("transforms_train.json")).unwrap();
    assert_ne!(ta, tc);
    assert_ne!(fa, fc);
}

#[test]
fn include_cycle_is_an_error_not_a_hang() {
    let d = tempfile::tempdir().unwrap();
    let p = write(d.path(), "self.ron", "Composite(name: \"loop\", scenes: [(file: \"self.ron\")])");
    let msg = load_scene(&p).unwrap_err().to_string();
    assert!(msg.contains("self.ron") && msg.contains("nested deeper"), "{msg}");
}
