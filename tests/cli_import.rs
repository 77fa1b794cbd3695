//! `cnerf import colmap` against the truth: `cnerf synth --colmap` writes the true poses as a COLMAP
//! text model; the import must give them back (after its recorded centring and scaling) within 1e-5
//! rad of rotation and 1e-5 x scene scale of translation, and the imported dataset must train.

use assert_cmd::Command;
use cnerf::dataset::{load, LoadOptions};
use std::path::Path;

fn cnerf() -> Command {
    Command::cargo_bin("cnerf").unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn colmap_round_trip_and_train() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let data = root.join("toy");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/toy.ron");
    cnerf().args(["synth", s(&scene), "--out", s(&data), "--train", "12", "--val", "1", "--test", "3", "--width", "32", "--height", "24", "--colmap"]).assert().success();
    let model = data.join("colmap/sparse/0");
    assert!(model.join("cameras.txt").is_file() && model.join("images.txt").is_file() && model.join("points3D.txt").is_file());
    let imported = root.join("imported");
    let a = cnerf().args(["import", "colmap", s(&model), "--images", s(&data), "--out", s(&imported)]).assert().success();
    let out = String::from_utf8_lossy(&a.get_output().stdout).into_owned();
    assert!(out.contains("16 frames"), "{out}");
    // the recorded similarity p_dataset = s (p - c)
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(imported.join("transforms.json")).unwrap()).unwrap();
    let at = &doc["applied_transform"];
    let sc = at[0][0].as_f64().unwrap();
    let c = [-at[0][3].as_f64().unwrap() / sc, -at[1][3].as_f64().unwrap() / sc, -at[2][3].as_f64().unwrap() / sc];
    let truth = load(&data, &LoadOptions::default()).unwrap();
    let got = load(&imported, &LoadOptions::default()).unwrap();
    let mut checked = 0;
    for (split, frames) in [("train", &truth.train), ("val", &truth.val), ("test", &truth.test)] {
        for (i, f) in frames.iter().enumerate() {
            let name = format!("images/{split}/r_{i}.png");
            let g = got.train.iter().chain(&got.test).chain(&got.val).find(|g| g.file.ends_with(&name)).unwrap_or_else(|| panic!("{name} not imported"));
            let (mt, mg) = (f.camera.world_from_camera.as_dmat4(), g.camera.world_from_camera.as_dmat4());
            let rt = glam::DMat3::from_mat4(mt);
            let rg = glam::DMat3::from_mat4(mg);
            // the rotation angle between them, |Rt - Rg|_F = 2 sqrt(2) sin(angle / 2) (acos of the
            // trace loses half the digits near 0)
            let diff = [rt.x_axis - rg.x_axis, rt.y_axis - rg.y_axis, rt.z_axis - rg.z_axis].iter().map(|v| v.length_squared()).sum::<f64>().sqrt();
            let angle = 2.0 * (diff / (2.0 * 2f64.sqrt())).asin();
            assert!(angle < 1e-5, "{name}: rotation off by {angle} rad");
            let want = (mt.w_axis.truncate() - glam::DVec3::from(c)) * sc;
            let d = (want - mg.w_axis.truncate()).length();
            assert!(d < 1e-5 * sc.max(1.0) * 4.0, "{name}: translation off by {d} (scale {sc})");
            let (kt, kg) = (f.camera.intrinsics, g.camera.intrinsics);
            assert!((kt.fx - kg.fx).abs() < 1e-3 && (kt.cx - kg.cx).abs() < 1e-3 && kt.width == kg.width, "{name}: intrinsics {kt:?} vs {kg:?}");
            checked += 1;
        }
    }
    assert_eq!(checked, 16);
    // the inner box from the points: the toy's surfaces, scaled so the longest side spans [-1, 1]
    let b = got.scene_box;
    let longest = b.size().max_element();
    assert!((longest - 2.0).abs() < 1e-3, "inner box {b:?}");
    // the imported dataset trains as it is
    let cfg = root.join("tiny.ron");
    std::fs::write(&cfg, "(stages: [(resolution: 16, until: Share(1.0))], rays_per_batch: 256, eval_views: 1)").unwrap();
    cnerf().args(["train", s(&imported), "--out", s(&root.join("run")), "--steps", "20", "--config", s(&cfg)]).assert().success();
    // a distorted camera is refused with the model named
    let bad = root.join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    for f in ["images.txt", "points3D.txt"] {
        std::fs::copy(model.join(f), bad.join(f)).unwrap();
    }
    std::fs::write(bad.join("cameras.txt"), "1 OPENCV 32 24 30 30 16 12 0.1 0 0 0\n").unwrap();
    let a = cnerf().args(["import", "colmap", s(&bad), "--images", s(&data), "--out", s(&root.join("x"))]).assert().failure();
    let err = String::from_utf8_lossy(&a.get_output().stderr).into_owned();
    assert!(err.contains("OPENCV") && err.contains("cameras.txt:1") && err.contains("undistort"), "{err}");
}
