//! Dataset loader tests on tiny fixtures written to a temp dir: both dialects and every bad input.

use super::*;
use crate::io::{write_png, RgbaImage};
use serde_json::json;
use std::fs;

fn write_img(path: &Path, w: usize, h: usize, alpha: f32) {
    fs::create_dir_all(path.parent().unwrap()).unwrap();
    let mut img = RgbaImage::new(w, h);
    for p in &mut img.pixels {
        *p = [0.5, 0.25, 1.0, alpha];
    }
    write_png(path, &img).unwrap();
}

fn pose(z: f64) -> serde_json::Value {
    json!([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, z], [0.0, 0.0, 0.0, 1.0]])
}

fn synthetic_fixture(dir: &Path) {
    for (split, n) in [("train", 3), ("val", 1), ("test", 2)] {
        let frames: Vec<_> = (0..n)
            .map(|i| {
                write_img(&dir.join(format!("{split}/r_{i}.png")), 8, 6, 0.5);
                json!({"file_path": format!("./{split}/r_{i}"), "transform_matrix": pose(4.0), "rotation": 0.1})
            })
            .collect();
        fs::write(dir.join(format!("transforms_{split}.json")), json!({"camera_angle_x": 0.69, "frames": frames}).to_string()).unwrap();
    }
}

fn ngp_fixture(dir: &Path, extra_top: serde_json::Value, extra_frame: serde_json::Value) {
    let frames: Vec<_> = (0..10)
        .map(|i| {
            write_img(&dir.join(format!("images/{i:03}.png")), 8, 6, 1.0);
            let mut f = json!({"file_path": format!("images/{i:03}.png"), "transform_matrix": pose(3.0)});
            if i == 2 {
                for (k, v) in extra_frame.as_object().unwrap() {
                    f[k] = v.clone();
                }
            }
            f
        })
        .collect();
    let mut top = json!({"fl_x": 10.0, "fl_y": 11.0, "cx": 4.0, "cy": 3.0, "w": 8, "h": 6, "aabb_scale": 2, "frames": frames});
    for (k, v) in extra_top.as_object().unwrap() {
        top[k] = v.clone();
    }
    fs::write(dir.join("transforms.json"), top.to_string()).unwrap();
}

fn err(dir: &Path) -> String {
    load(dir, &LoadOptions::default()).unwrap_err().to_string()
}

#[test]
fn synthetic_loads_with_intrinsics_from_angle() {
    let d = tempfile::tempdir().unwrap();
    synthetic_fixture(d.path());
    let ds = load(d.path(), &LoadOptions::default()).unwrap();
    assert_eq!((ds.train.len(), ds.val.len(), ds.test.len()), (3, 1, 2));
    let k = ds.train[0].camera.intrinsics;
    assert_eq!((k.width, k.height), (8, 6));
    assert!((k.fx - 4.0 / (0.345f32).tan()).abs() < 1e-4);
    assert_eq!(ds.scene_box, Aabb::cube(1.5));
    assert!(ds.has_alpha);
    assert_eq!(ds.dialect, Dialect::NerfSynthetic);
}

#[test]
fn ngp_loads_with_holdout_and_overrides() {
    let d = tempfile::tempdir().unwrap();
    ngp_fixture(d.path(), json!({}), json!({"fl_x": 20.0}));
    let ds = load(d.path(), &LoadOptions::default()).unwrap();
    assert_eq!((ds.train.len(), ds.test.len()), (8, 2)); // frames 0 and 8 are held out
    assert_eq!(ds.scene_box, Aabb::cube(2.0));
    let f2 = ds.train.iter().find(|f| f.file.ends_with("002.png")).unwrap();
    assert_eq!(f2.camera.intrinsics.fx, 20.0);
    assert_eq!(ds.train[0].camera.intrinsics.fy, 11.0);
    assert!(!ds.has_alpha);
}

#[test]
fn downscale_scales_intrinsics_and_averages() {
    let d = tempfile::tempdir().unwrap();
    ngp_fixture(d.path(), json!({}), json!({}));
    let ds = load(d.path(), &LoadOptions { downscale: 2, ..Default::default() }).unwrap();
    let k = ds.train[0].camera.intrinsics;
    assert_eq!((k.width, k.height, k.fx, k.cx), (4, 3, 5.0, 2.0));
    assert_eq!(ds.train[0].image.width, 4);
    let img = RgbaImage { width: 2, height: 2, pixels: vec![[1.0, 0.0, 0.0, 1.0], [0.0, 0.0, 1.0, 1.0], [0.0, 1.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]] };
    let s = downscale_area(&img, 2);
    assert_eq!(s.pixels[0], [0.5, 0.0, 0.5, 0.5]);
}

#[test]
fn bad_inputs_name_file_and_field() {
    // distortion
    let d = tempfile::tempdir().unwrap();
    ngp_fixture(d.path(), json!({"k1": 0.1}), json!({}));
    let e = err(d.path());
    assert!(e.contains("transforms.json") && e.contains("k1") && e.contains("distortion"), "{e}");
    // zero distortion is fine
    let d = tempfile::tempdir().unwrap();
    ngp_fixture(d.path(), json!({"k1": 0.0, "p1": 0.0, "camera_model": "OPENCV"}), json!({}));
    assert!(load(d.path(), &LoadOptions::default()).is_ok());
    // size mismatch
    let d = tempfile::tempdir().unwrap();
    ngp_fixture(d.path(), json!({"w": 9}), json!({}));
    let e = err(d.path());
    assert!(e.contains("8x6") && e.contains("9x6"), "{e}");
    // unknown field, top level and per frame
    let d = tempfile::tempdir().unwrap();
    ngp_fixture(d.path(), json!({"fl_z": 3}), json!({}));
    let e = err(d.path());
    assert!(e.contains("fl_z") && e.contains("transforms.json"), "{e}");
    let d = tempfile::tempdir().unwrap();
    ngp_fixture(d.path(), json!({}), json!({"bogus": 1}));
    let e = err(d.path());
    assert!(e.contains("bogus"), "{e}");
    // singular matrix
    let d = tempfile::tempdir().unwrap();
    ngp_fixture(d.path(), json!({}), json!({"transform_matrix": [[0,0,0,0],[0,0,0,0],[0,0,0,0],[0,0,0,1]]}));
    let e = err(d.path());
    assert!(e.contains("frames[2].transform_matrix") && e.contains("invertible"), "{e}");
    // non-finite matrix (JSON has no NaN literal; a huge exponent overflows to inf)
    let d = tempfile::tempdir().unwrap();
    ngp_fixture(d.path(), json!({}), json!({}));
    let t = fs::read_to_string(d.path().join("transforms.json")).unwrap().replacen("3.0", "1e999", 1);
    fs::write(d.path().join("transforms.json"), t).unwrap();
    let e = err(d.path());
    assert!(e.contains("transforms.json"), "{e}");
    // missing image
    let d = tempfile::tempdir().unwrap();
    synthetic_fixture(d.path());
    fs::remove_file(d.path().join("train/r_1.png")).unwrap();
    let e = err(d.path());
    assert!(e.contains("train/r_1.png") && e.contains("missing"), "{e}");
    // unreadable image
    let d = tempfile::tempdir().unwrap();
    synthetic_fixture(d.path());
    fs::write(d.path().join("train/r_1.png"), b"not a png").unwrap();
    let e = err(d.path());
    assert!(e.contains("train/r_1.png"), "{e}");
    // empty split
    let d = tempfile::tempdir().unwrap();
    synthetic_fixture(d.path());
    fs::write(d.path().join("transforms_test.json"), json!({"camera_angle_x": 0.69, "frames": []}).to_string()).unwrap();
    let e = err(d.path());
    assert!(e.contains("transforms_test.json") && e.contains("no frames"), "{e}");
    // bad angle, syntax error with line
    let d = tempfile::tempdir().unwrap();
    synthetic_fixture(d.path());
    fs::write(d.path().join("transforms_val.json"), json!({"camera_angle_x": -1.0, "frames": []}).to_string()).unwrap();
    assert!(err(d.path()).contains("camera_angle_x"));
    fs::write(d.path().join("transforms_val.json"), "{\n \"camera_angle_x\": 0.5,\n \"frames\": [,]\n}").unwrap();
    let e = err(d.path());
    assert!(e.contains("transforms_val.json") && e.contains("line 3"), "{e}");
    // not a dataset
    let d = tempfile::tempdir().unwrap();
    assert!(err(d.path()).contains("not a dataset"));
}

#[test]
fn masked_and_opaque_images_do_not_mix_and_opaque_data_has_no_alpha() {
    let d = tempfile::tempdir().unwrap();
    synthetic_fixture(d.path());
    // all RGBA: fine, and has alpha
    let ds = load(d.path(), &LoadOptions::default()).unwrap();
    assert!(ds.has_alpha && ds.train.iter().all(|f| f.alpha_channel));
    // one train image rewritten as RGB (no alpha channel)
    let rgb = d.path().join("train/r_1.png");
    image::RgbImage::from_pixel(8, 6, image::Rgb([100, 50, 200])).save(&rgb).unwrap();
    let e = load(d.path(), &LoadOptions::default()).unwrap_err().to_string();
    assert!(e.contains("r_1.png") && e.contains("r_0.png") && e.contains("alpha channel"), "{e}");
    // every image RGB: an opaque dataset, no random backgrounds
    for (split, n) in [("train", 3), ("val", 1), ("test", 2)] {
        for i in 0..n {
            image::RgbImage::from_pixel(8, 6, image::Rgb([100, 50, 200])).save(d.path().join(format!("{split}/r_{i}.png"))).unwrap();
        }
    }
    let ds = load(d.path(), &LoadOptions::default()).unwrap();
    assert!(!ds.has_alpha && ds.train.iter().all(|f| !f.alpha_channel));
}
