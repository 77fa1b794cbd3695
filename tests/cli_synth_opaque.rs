//! `cnerf synth` on an opaque, capture-like scene (environment + ground + exposure + pose noise),
//! read back through the dataset loader.

use assert_cmd::Command;
use std::path::Path;

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).expect("valid JSON")
}

#[test]
fn synth_of_an_opaque_scene_loads_as_an_opaque_dataset() {
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("opaque.ron");
    let src = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/garden_synth_exposure.ron")).unwrap();
    let src = src.replace("seed: 0,\n", "seed: 0, pose_noise: PoseNoise(rotation_deg: 1.0, translation: 0.02),\n");
    assert!(src.contains("PoseNoise"));
    std::fs::write(&scene, src).unwrap();
    let out = d.path().join("ds");
    let assert = Command::cargo_bin("cnerf")
        .unwrap()
        .args(["synth", scene.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .args(["--train", "4", "--val", "1", "--test", "2", "--width", "24", "--height", "24", "--spp", "1"])
        .assert()
        .success();
    let stdout = String::from_utf8_lossy(&assert.get_output().stdout).to_string();
    assert!(stdout.contains("4 train / 1 val / 2 test") && stdout.contains("24x24"), "{stdout}");

    let ds = cnerf::dataset::load(&out, &cnerf::dataset::LoadOptions::default()).expect("loads as a dataset");
    assert!(!ds.has_alpha);
    assert_eq!((ds.train.len(), ds.val.len(), ds.test.len()), (4, 1, 2));
    for f in ds.train.iter().chain(&ds.val).chain(&ds.test) {
        assert!(!f.alpha_channel, "{}", f.file.display());
        assert_eq!((f.image.width, f.image.height), (24, 24));
        assert!(f.image.pixels.iter().all(|p| p[3] == 1.0));
    }
    // the box is the objects' box, not the ground's
    assert_eq!((ds.scene_box.min.to_array(), ds.scene_box.max.to_array()), ([-1.0; 3], [1.0; 3]));

    let info = json(&out.join("scene_info.json"));
    assert_eq!(info["opaque"], true);
    assert_eq!(info["aabb"], serde_json::json!([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]));
    for (split, n) in [("train", 4), ("val", 1), ("test", 2)] {
        assert_eq!(info["exposure"]["per_image"][split].as_array().unwrap().len(), n);
        assert_eq!(info["pose_noise"]["true_transform_matrix"][split].as_array().unwrap().len(), n);
    }
    let recorded = json(&out.join("transforms_train.json"));
    assert_ne!(recorded["frames"][0]["transform_matrix"], info["pose_noise"]["true_transform_matrix"]["train"][0]);
    let test = json(&out.join("transforms_test.json"));
    assert_eq!(test["frames"][1]["transform_matrix"], info["pose_noise"]["true_transform_matrix"]["test"][1]);
    // `cnerf info` reads it too and calls it opaque
    let out = Command::cargo_bin("cnerf").unwrap().args(["info", out.to_str().unwrap()]).assert().success();
    let text = String::from_utf8_lossy(&out.get_output().stdout).to_string();
    assert!(text.contains("alpha: no"), "{text}");
}
