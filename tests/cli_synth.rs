//! `cnerf synth` against the built binary, in temp dirs.

#![allow(clippy::needless_range_loop)] // numeric checks index several arrays by one variable

use assert_cmd::Command;
use std::path::Path;

fn scenes() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes")
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).expect("valid JSON")
}

#[test]
fn synth_writes_a_nerf_synthetic_dataset() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("tmp");
    let assert = Command::cargo_bin("cnerf")
        .unwrap()
        .args(["synth", scenes().join("toy.ron").to_str().unwrap(), "--out", out.to_str().unwrap()])
        .args(["--train", "3", "--val", "1", "--test", "2", "--width", "32", "--height", "32"])
        .assert()
        .success();
    let stdout = String::from_utf8_lossy(&assert.get_output().stdout).to_string();
    assert!(stdout.contains("3 train / 1 val / 2 test") && stdout.contains("32x32"), "{stdout}");

    for (split, n) in [("train", 3usize), ("val", 1), ("test", 2)] {
        let t = json(&out.join(format!("transforms_{split}.json")));
        let angle = t["camera_angle_x"].as_f64().expect("camera_angle_x");
        assert!((angle - 0.6911112).abs() < 1e-6);
        let frames = t["frames"].as_array().expect("frames");
        assert_eq!(frames.len(), n);
        for (i, f) in frames.iter().enumerate() {
            assert_eq!(f["file_path"], format!("./{split}/r_{i}"));
            let m = f["transform_matrix"].as_array().expect("matrix");
            assert_eq!(m.len(), 4);
            let rows: Vec<Vec<f64>> = m.iter().map(|r| r.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect()).collect();
            assert!(rows.iter().all(|r| r.len() == 4));
            assert_eq!(rows[3], vec![0.0, 0.0, 0.0, 1.0]);
            // Camera centre at the toy rig radius, rotation orthonormal.
            let c = (rows[0][3].powi(2) + rows[1][3].powi(2) + rows[2][3].powi(2)).sqrt();
            assert!((c - 2.2).abs() < 1e-4, "camera distance {c}");
            for a in 0..3 {
                let col: f64 = (0..3).map(|r| rows[r][a] * rows[r][a]).sum();
                assert!((col - 1.0).abs() < 1e-5);
            }
            let img = cnerf::io::read_png(&out.join(format!("{split}/r_{i}.png"))).expect("png");
            assert_eq!((img.width, img.height), (32, 32));
            assert!(img.pixels.iter().any(|p| p[3] == 1.0) && img.pixels.iter().any(|p| p[3] == 0.0), "object and background");
        }
    }
    for i in 0..2 {
        let l = cnerf::io::read_exr(&out.join(format!("test/r_{i}_depth.exr"))).expect("exr");
        let z = l.depth.expect("Z channel");
        assert_eq!(z.len(), 32 * 32);
        for (p, z) in l.rgba.pixels.iter().zip(&z) {
            if p[3] == 0.0 {
                assert_eq!(*z, f32::INFINITY);
            } else {
                assert!(*z > 2.2 - 0.5 && *z < 2.2 + 0.5, "{z}");
            }
        }
    }
    let info = json(&out.join("scene_info.json"));
    assert_eq!(info["scene"], "toy");
    assert_eq!(info["renderer"], "cnerf sdf");
    assert_eq!(info["world_up"], "+Z");
    // the toy declares a tight box (scenes/toy.ron)
    assert_eq!(info["aabb"], serde_json::json!([[-0.4, -0.4, -0.4], [0.4, 0.4, 0.4]]));
    assert!(!out.join("val/r_1.png").exists() && !out.join("train/r_0_depth.exr").exists());
}

#[test]
fn every_scene_file_synthesizes() {
    let mut files: Vec<_> = std::fs::read_dir(scenes()).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "ron")).collect();
    files.sort();
    assert!(files.len() >= 5, "{files:?}");
    for f in files {
        let d = tempfile::tempdir().unwrap();
        Command::cargo_bin("cnerf")
            .unwrap()
            .args(["synth", f.to_str().unwrap(), "--out", d.path().to_str().unwrap()])
            .args(["--train", "1", "--val", "1", "--test", "1", "--width", "12", "--height", "10", "--spp", "1"])
            .assert()
            .success();
        assert!(d.path().join("test/r_0_depth.exr").exists(), "{}", f.display());
        // the dataset reads back through `cnerf info`
        let out = Command::cargo_bin("cnerf").unwrap().args(["info", d.path().to_str().unwrap()]).assert().success();
        let text = String::from_utf8_lossy(&out.get_output().stdout).to_string();
        assert!(text.contains("train 1, val 1, test 1") && text.contains("resolution 12x10"), "{}: {text}", f.display());
    }
}

#[test]
fn info_reads_the_third_party_datasets() {
    for name in ["cornell", "spheres"] {
        let Some(dir) = common_dataset(name) else { continue };
        let out = Command::cargo_bin("cnerf").unwrap().args(["info", dir.to_str().unwrap()]).assert().success();
        let text = String::from_utf8_lossy(&out.get_output().stdout).to_string();
        assert!(text.contains("train 100, val 10, test 25") && text.contains("resolution 200x200"), "{text}");
    }
}

fn common_dataset(name: &str) -> Option<std::path::PathBuf> {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data").join(name);
    if p.join("transforms_train.json").is_file() {
        Some(p)
    } else if std::env::var("CNERF_REQUIRE_DATA").as_deref() == Ok("1") {
        panic!("{} is required (CNERF_REQUIRE_DATA=1)", p.display());
    } else {
        eprintln!("SKIPPED: shared dataset {} not present", p.display());
        None
    }
}

#[test]
fn typo_reports_file_and_line() {
    let d = tempfile::tempdir().unwrap();
    let src = std::fs::read_to_string(scenes().join("toy.ron")).unwrap();
    let bad = src.replacen("Torus(major", "Torus(majr", 1);
    let line = bad.lines().position(|l| l.contains("majr")).unwrap() + 1;
    let p = d.path().join("broken.ron");
    std::fs::write(&p, bad).unwrap();
    let out = Command::cargo_bin("cnerf").unwrap().args(["synth", p.to_str().unwrap(), "--out", d.path().join("o").to_str().unwrap()]).assert().failure();
    let err = String::from_utf8_lossy(&out.get_output().stderr).to_string();
    assert!(err.contains(&format!("broken.ron:{line}:")) && err.contains("majr"), "{err}");
}

#[test]
fn bad_spp_is_rejected_before_work() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("o");
    let r = Command::cargo_bin("cnerf").unwrap().args(["synth", scenes().join("toy.ron").to_str().unwrap(), "--out", out.to_str().unwrap(), "--spp", "3"]).assert().failure();
    assert!(String::from_utf8_lossy(&r.get_output().stderr).contains("perfect square"));
    assert!(!out.exists());
}
