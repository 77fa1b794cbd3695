//! `cnerf render` and `cnerf eval` against the built binary, on a tiny synthesised and briefly
//! trained run, in temp dirs.

mod common;

use assert_cmd::Command;
use std::path::{Path, PathBuf};

const W: usize = 24;

fn cnerf() -> Command {
    Command::new(common::cnerf_bin())
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

/// A dataset of only `from`'s test split (as an edit's ground truth has), copied into `to`.
fn copy_test_split(from: &Path, to: &Path) {
    std::fs::create_dir_all(to.join("test")).unwrap();
    std::fs::copy(from.join("transforms_test.json"), to.join("transforms_test.json")).unwrap();
    for e in std::fs::read_dir(from.join("test")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to.join("test").join(e.file_name())).unwrap();
    }
}

fn stdout_of(a: &assert_cmd::assert::Assert) -> String {
    String::from_utf8_lossy(&a.get_output().stdout).into_owned()
}

fn stderr_of(a: &assert_cmd::assert::Assert) -> String {
    String::from_utf8_lossy(&a.get_output().stderr).into_owned()
}

/// A 24x24 toy dataset (8 train, 1 val, 2 test) and two runs on it trained with different seeds.
struct Fixture {
    _dir: tempfile::TempDir,
    data: PathBuf,
    run: PathBuf,
    run2: PathBuf,
    root: PathBuf,
}

fn fixture() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().to_path_buf();
    let data = root.join("toyds");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/toy.ron");
    cnerf()
        .args(["synth", s(&scene), "--out", s(&data), "--train", "8", "--val", "1", "--test", "2", "--width", "24", "--height", "24"])
        .assert()
        .success();
    let cfg = root.join("tiny.ron");
    std::fs::write(&cfg, "(stages: [(resolution: 16, until: Share(1.0))], rays_per_batch: 256, eval_views: 1)").unwrap();
    let run = root.join("run");
    let run2 = root.join("run2");
    for (out, seed) in [(&run, "1"), (&run2, "2")] {
        cnerf().args(["train", s(&data), "--out", s(out), "--steps", "40", "--config", s(&cfg), "--seed", seed]).assert().success();
    }
    Fixture { _dir: dir, data, run, run2, root }
}

fn check_view(dir: &Path, view: &str, w: usize, h: usize) {
    let png = cnerf::io::read_png(&dir.join(format!("{view}.png"))).unwrap_or_else(|e| panic!("{view}.png: {e}"));
    assert_eq!((png.width, png.height), (w, h), "{view}.png size");
    let exr = cnerf::io::read_exr(&dir.join(format!("{view}.exr"))).unwrap_or_else(|e| panic!("{view}.exr: {e}"));
    assert_eq!((exr.rgba.width, exr.rgba.height), (w, h), "{view}.exr size");
    let z = exr.depth.unwrap_or_else(|| panic!("{view}.exr has no Z channel"));
    assert_eq!(z.len(), w * h);
    // Z is +inf exactly where the render has (almost) no opacity, positive and finite elsewhere
    for (p, z) in exr.rgba.pixels.iter().zip(&z) {
        assert!(p.iter().all(|v| v.is_finite() && (0.0..=1.0).contains(v)), "{view}: rgba {p:?}");
        assert!(*z == f32::INFINITY || (z.is_finite() && *z > 0.0), "{view}: z {z}");
        if z.is_finite() {
            assert!(p[3] >= cnerf::render::image::DEPTH_OPACITY_FLOOR, "{view}: depth where alpha is {}", p[3]);
        }
    }
}

fn pngs_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".png"))
        .collect();
    v.sort();
    v
}

#[test]
fn render_and_eval_a_trained_run() {
    let f = fixture();

    // default: the test split of the run's own dataset
    let out = f.root.join("out_test");
    let a = cnerf().args(["render", s(&f.run), "--out", s(&out)]).assert().success();
    let text = stdout_of(&a);
    assert!(text.contains("toyds/r_0") && text.contains("ms/frame over 2 frames"), "{text}");
    assert_eq!(pngs_in(&out.join("toyds")), vec!["r_0.png", "r_1.png"]);
    for v in ["r_0", "r_1"] {
        check_view(&out.join("toyds"), v, W, W);
    }
    // white background: the PNG is opaque; --background none keeps the alpha of the EXR
    let png = cnerf::io::read_png(&out.join("toyds/r_0.png")).unwrap();
    assert!(png.pixels.iter().all(|p| p[3] == 1.0));
    let out_none = f.root.join("out_none");
    cnerf().args(["render", s(&f.run), "--out", s(&out_none), "--background", "none", "--split", "val"]).assert().success();
    let png = cnerf::io::read_png(&out_none.join("toyds/r_0.png")).unwrap();
    let exr = cnerf::io::read_exr(&out_none.join("toyds/r_0.exr")).unwrap();
    for (p, e) in png.pixels.iter().zip(&exr.rgba.pixels) {
        assert!((p[3] - e[3]).abs() <= 0.5 / 255.0 + 1e-6, "png alpha {} vs exr alpha {}", p[3], e[3]);
    }

    // orbit
    let out_orbit = f.root.join("out_orbit");
    cnerf().args(["render", s(&f.run), "--out", s(&out_orbit), "--orbit", "3", "--width", "20", "--height", "16"]).assert().success();
    assert_eq!(pngs_in(&out_orbit.join("toyds")), vec!["orbit_000.png", "orbit_001.png", "orbit_002.png"]);
    for i in 0..3 {
        check_view(&out_orbit.join("toyds"), &format!("orbit_{i:03}"), 20, 16);
    }

    // nerfstudio camera path, flat and nested matrices, extra keys ignored
    let cp = f.root.join("camera_path.json");
    std::fs::write(
        &cp,
        r#"{"camera_type": "perspective", "render_height": 18, "render_width": 22, "fps": 24, "seconds": 1,
            "keyframes": [], "smoothness_value": 0.5, "is_cycle": false, "crop": null,
            "camera_path": [
              {"camera_to_world": [1, 0, 0, 0,  0, 0, -1, -2.5,  0, 1, 0, 0.3,  0, 0, 0, 1], "fov": 40, "aspect": 1.2},
              {"camera_to_world": [[0, 0, 1, 2.5], [1, 0, 0, 0], [0, 1, 0, 0.3], [0, 0, 0, 1]], "fov": 40, "aspect": 1.2}
            ]}"#,
    )
    .unwrap();
    let out_path = f.root.join("out_path");
    let a = cnerf().args(["render", s(&f.run), "--out", s(&out_path), "--camera-path", s(&cp)]).assert().success();
    assert!(!stderr_of(&a).contains("unknown keys"), "{}", stderr_of(&a));
    assert_eq!(pngs_in(&out_path.join("toyds")), vec!["frame_00000.png", "frame_00001.png"]);
    for v in ["frame_00000", "frame_00001"] {
        check_view(&out_path.join("toyds"), v, 22, 18);
    }

    // a volume file with the run's renderer renders like the run directory
    let vol = f.run.join("volumes/toyds.safetensors");
    let out_vol = f.root.join("out_vol");
    let rf = f.run.join("renderer.safetensors");
    cnerf().args(["render", s(&vol), "--renderer", s(&rf), "--out", s(&out_vol), "--data", s(&f.data)]).assert().success();
    let a = cnerf::io::read_exr(&out.join("toyds/r_1.exr")).unwrap();
    let b = cnerf::io::read_exr(&out_vol.join("toyds/r_1.exr")).unwrap();
    assert_eq!(a, b, "same volume, renderer, occupancy rebuild and cameras give the same image");

    // eval
    let a = cnerf().args(["eval", s(&f.run)]).assert().success();
    let text = stdout_of(&a);
    let line = text.lines().find(|l| l.starts_with("PSNR ")).unwrap_or_else(|| panic!("no PSNR line in\n{text}"));
    assert!(line.ends_with("(2 views, srgb blend, 1 spp, step 1 voxel)"), "{line}");
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(f.run.join("eval_test.json")).expect("eval_test.json")).unwrap();
    let views = report["views"].as_array().expect("views");
    assert_eq!(views.len(), 2);
    let mut sum = 0.0;
    for v in views {
        let p = v["psnr"].as_f64().expect("finite psnr");
        let q = v["ssim"].as_f64().expect("finite ssim");
        assert!(p.is_finite() && p > 0.0 && (-1.0..=1.0).contains(&q), "{v}");
        sum += p;
    }
    let mean = report["mean_psnr"].as_f64().unwrap();
    assert!((mean - sum / 2.0).abs() < 1e-9);
    assert!(line.contains(&format!("{mean:.2} dB")), "{line} vs {mean}");
    assert_eq!(report["blend"], "Srgb", "the report names its blend");
    let object = report["mean_psnr_object"].as_f64().expect("object-pixel PSNR");
    assert!(line.contains(&format!("object {object:.2} dB")), "{line} vs {object}");
    // the linear-light blend is an option with a name, and it scores differently here
    let lin_json = f.root.join("reports/linear.json");
    cnerf().args(["eval", s(&f.run), "--blend", "linear", "--out", s(&lin_json)]).assert().success();
    let lin: serde_json::Value = serde_json::from_slice(&std::fs::read(&lin_json).unwrap()).unwrap();
    assert_eq!(lin["blend"], "Linear");
    assert!((lin["mean_psnr"].as_f64().unwrap() - mean).abs() > 1e-3, "blends should differ on a soft-edged toy: {} vs {mean}", lin["mean_psnr"]);
    // ground truth with only a test split (as an edit's ground truth has) scores and renders
    let test_only = f.root.join("test_only");
    copy_test_split(&f.data, &test_only);
    let a = cnerf().args(["eval", s(&vol), "--renderer", s(&rf), "--data", s(&test_only), "--out", s(&f.root.join("reports/test_only.json"))]).assert().success();
    assert!(stdout_of(&a).contains(&format!("PSNR {mean:.2} dB")), "test-only ground truth scores as the full dataset: {}", stdout_of(&a));
    cnerf().args(["render", s(&vol), "--renderer", s(&rf), "--data", s(&test_only), "--out", s(&f.root.join("out_test_only"))]).assert().success();
    let a = cnerf().args(["eval", s(&vol), "--renderer", s(&rf), "--data", s(&test_only), "--split", "val", "--out", s(&f.root.join("reports/x.json"))]).assert().failure();
    assert!(stderr_of(&a).contains("val split is needed") && stderr_of(&a).contains("transforms_val.json"), "{}", stderr_of(&a));
    // --spp 4: the box filter of 4 stratified rays; not a square number is an error
    let a = cnerf().args(["eval", s(&f.run), "--spp", "4", "--out", s(&f.root.join("reports/spp4.json"))]).assert().success();
    assert!(stdout_of(&a).contains("4 spp"), "{}", stdout_of(&a));
    let a = cnerf().args(["eval", s(&f.run), "--spp", "3"]).assert().failure();
    assert!(stderr_of(&a).contains("square number"), "{}", stderr_of(&a));
    // --step-per-voxel: a coarser march scores close to the default one and is recorded; a
    // step out of range is refused by name, on render and on eval
    let coarse_json = f.root.join("reports/step2.json");
    let a = cnerf().args(["eval", s(&f.run), "--step-per-voxel", "2.0", "--out", s(&coarse_json)]).assert().success();
    assert!(stdout_of(&a).contains("step 2 voxel"), "{}", stdout_of(&a));
    let coarse: serde_json::Value = serde_json::from_slice(&std::fs::read(&coarse_json).unwrap()).unwrap();
    assert_eq!(coarse["step_per_voxel"].as_f64(), Some(2.0));
    let coarse_psnr = coarse["mean_psnr"].as_f64().unwrap();
    assert!((coarse_psnr - mean).abs() < 1.0 && coarse_psnr != mean, "step 2.0: {coarse_psnr} dB against {mean} dB at the default step");
    for cmd in ["eval", "render"] {
        let a = cnerf().args([cmd, s(&f.run), "--step-per-voxel", "0", "--out", s(&f.root.join("bad_step"))]).assert().failure();
        assert!(stderr_of(&a).contains("--step-per-voxel") && stderr_of(&a).contains("[0.05, 8]"), "{cmd}: {}", stderr_of(&a));
    }
    // renders on disk score as rendering them does (the EXR holds the same straight RGBA)
    let img_json = f.root.join("reports/images.json");
    cnerf().args(["eval", "--images", s(&out.join("toyds")), "--data", s(&f.data), "--out", s(&img_json)]).assert().success();
    let img: serde_json::Value = serde_json::from_slice(&std::fs::read(&img_json).unwrap()).unwrap();
    assert!((img["mean_psnr"].as_f64().unwrap() - mean).abs() < 0.05, "--images {} vs rendering {mean}", img["mean_psnr"]);
    // changed pixels: none against the same ground truth; against a copy with one view's image
    // altered, exactly the altered pixels
    let a = cnerf().args(["eval", s(&f.run), "--changed-against", s(&f.data), "--out", s(&f.root.join("reports/same.json"))]).assert().success();
    assert!(stdout_of(&a).contains("changed - (0.0 % of pixels)"), "{}", stdout_of(&a));
    let altered = f.root.join("altered");
    copy_test_split(&f.data, &altered);
    let p0 = altered.join("test/r_0.png");
    let mut im = cnerf::io::read_png(&p0).unwrap();
    for px in im.pixels.iter_mut().take(W) {
        *px = [1.0, 0.0, 0.0, 1.0];
    }
    cnerf::io::write_png(&p0, &im).unwrap();
    let ch_json = f.root.join("reports/changed.json");
    cnerf().args(["eval", s(&f.run), "--changed-against", s(&altered), "--out", s(&ch_json)]).assert().success();
    let ch: serde_json::Value = serde_json::from_slice(&std::fs::read(&ch_json).unwrap()).unwrap();
    let v0 = &ch["views"][0];
    assert_eq!(v0["view"], "r_0");
    let frac = v0["changed_fraction"].as_f64().unwrap();
    assert!(frac > 0.0 && frac <= 1.0 / W as f64 + 1e-9, "at most the first row changed: {frac}");
    assert!(v0["psnr_changed"].as_f64().is_some() && ch["views"][1]["psnr_changed"].is_null(), "{ch}");
    let out_json = f.root.join("reports/val.json");
    cnerf().args(["eval", s(&f.run), "--split", "val", "--data", s(&f.data), "--out", s(&out_json)]).assert().success();
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(&out_json).unwrap()).unwrap();
    assert_eq!(report["views"].as_array().unwrap().len(), 1);

    // a volume of another run (another renderer id) against this run's renderer
    let vol2 = f.run2.join("volumes/toyds.safetensors");
    let a = cnerf().args(["render", s(&vol2), "--renderer", s(&rf), "--out", s(&f.root.join("out_bad")), "--orbit", "1"]).assert().failure();
    let err = stderr_of(&a);
    assert!(err.contains("renderer mismatch") && err.contains(s(&vol2)) && err.contains(s(&rf)), "{err}");
    // the same through a run directory with --renderer overridden
    let a = cnerf().args(["eval", s(&f.run2), "--renderer", s(&rf)]).assert().failure();
    assert!(stderr_of(&a).contains("renderer mismatch"), "{}", stderr_of(&a));

    // missing files are named
    let missing_r = f.root.join("nope/renderer.safetensors");
    let a = cnerf().args(["render", s(&vol), "--renderer", s(&missing_r), "--out", s(&f.root.join("o1")), "--orbit", "1"]).assert().failure();
    assert!(stderr_of(&a).contains(s(&missing_r)), "{}", stderr_of(&a));
    let missing_cp = f.root.join("nope.json");
    let a = cnerf().args(["render", s(&f.run), "--out", s(&f.root.join("o2")), "--camera-path", s(&missing_cp)]).assert().failure();
    assert!(stderr_of(&a).contains(s(&missing_cp)), "{}", stderr_of(&a));
    let missing_d = f.root.join("no_dataset");
    let a = cnerf().args(["eval", s(&f.run), "--data", s(&missing_d)]).assert().failure();
    assert!(stderr_of(&a).contains(s(&missing_d)), "{}", stderr_of(&a));
}

#[test]
fn missing_inputs_are_named() {
    let d = tempfile::tempdir().unwrap();
    let missing = d.path().join("missing_run");
    let a = cnerf().args(["render", s(&missing), "--out", s(&d.path().join("o"))]).assert().failure();
    let err = stderr_of(&a);
    assert!(err.contains(s(&missing)) && err.contains("not found"), "{err}");
    // a directory that is not a run
    let a = cnerf().args(["eval", s(d.path())]).assert().failure();
    let err = stderr_of(&a);
    assert!(err.contains("summary.json") && err.contains("not found"), "{err}");
    // volume files without a renderer
    let v = d.path().join("v.safetensors");
    std::fs::write(&v, b"not a tensor file").unwrap();
    let a = cnerf().args(["render", s(&v), "--out", s(&d.path().join("o")), "--orbit", "1"]).assert().failure();
    assert!(stderr_of(&a).contains("no renderer"), "{}", stderr_of(&a));
}
