//! CLI tests of train / fit on tiny synthetic fixtures (run with --release: they train).

mod common;

use assert_cmd::Command;
use std::path::Path;

fn cnerf() -> Command {
    Command::new(common::cnerf_bin())
}

fn repo(p: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// Synthesize the toy at a small size.
fn toy(dir: &Path, size: u32, train: u32) {
    cnerf()
        .args(["synth", repo("scenes/toy.ron").to_str().unwrap(), "--out", dir.to_str().unwrap()])
        .args(["--width", &size.to_string(), "--height", &size.to_string(), "--train", &train.to_string(), "--val", "1", "--test", "3"])
        .assert()
        .success();
}

fn tiny_config(dir: &Path, body: &str) -> std::path::PathBuf {
    let p = dir.join("tiny.ron");
    std::fs::write(&p, format!("(stages: [(resolution: 16, until: Share(0.3)), (resolution: 32, until: Share(0.7))], rays_per_batch: 512, eval_views: 2, eval_every_seconds: 1000.0, {body})")).unwrap();
    p
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn train_writes_outputs_and_fit_leaves_the_renderer_untouched() {
    let t = tempfile::tempdir().unwrap();
    let (a, b) = (t.path().join("a"), t.path().join("b"));
    toy(&a, 24, 12);
    toy(&b, 24, 8);
    let cfg = tiny_config(t.path(), "");
    let run = t.path().join("run");
    // two scenes, one renderer
    cnerf().args(["train", a.to_str().unwrap(), b.to_str().unwrap(), "--out", run.to_str().unwrap(), "--steps", "60", "--config", cfg.to_str().unwrap()]).assert().success();
    for f in ["renderer.safetensors", "volumes/a.safetensors", "volumes/b.safetensors", "log.csv", "psnr_vs_time.png", "summary.json", "checkpoint/state.json"] {
        assert!(run.join(f).is_file(), "missing {f}");
    }
    let s = summary(&run);
    assert_eq!(s["steps"], 60);
    assert_eq!(s["blend"], "Srgb", "the run records the field's blend, the default");
    assert_eq!(s["background"]["Expected"]["mean"], 0.5, "and its training background, the random one's expectation: {}", s["background"]);
    assert_eq!(s["scenes"].as_array().unwrap().len(), 2);
    let csv = std::fs::read_to_string(run.join("log.csv")).unwrap();
    assert!(csv.starts_with("seconds,step,resolution,train_loss,test_psnr,scene\n") && csv.lines().count() >= 3, "{csv}");
    // fit a third volume against the frozen renderer: the renderer file is bit-identical afterwards
    let rfile = run.join("renderer.safetensors");
    let before = std::fs::read(&rfile).unwrap();
    let fit = t.path().join("fit");
    cnerf().args(["fit", "--renderer", rfile.to_str().unwrap(), a.to_str().unwrap(), "--out", fit.to_str().unwrap(), "--steps", "30", "--config", cfg.to_str().unwrap()]).assert().success();
    assert_eq!(std::fs::read(&rfile).unwrap(), before);
    assert!(fit.join("volumes/a.safetensors").is_file() && !fit.join("renderer.safetensors").exists());
    let fs = summary(&fit);
    assert_eq!(fs["frozen_renderer"], true);
    // --blend linear is a named option on fit (and train), recorded in the summary
    let fit_lin = t.path().join("fit_lin");
    cnerf().args(["fit", "--renderer", rfile.to_str().unwrap(), a.to_str().unwrap(), "--out", fit_lin.to_str().unwrap(), "--steps", "10", "--config", cfg.to_str().unwrap(), "--blend", "linear"]).assert().success();
    assert_eq!(summary(&fit_lin)["blend"], "Linear");
    assert_eq!(fs["renderer_id"], s["renderer_id"]);
}

#[test]
fn resume_continues_from_the_checkpoint() {
    let t = tempfile::tempdir().unwrap();
    let a = t.path().join("a");
    toy(&a, 16, 6);
    let cfg = tiny_config(t.path(), "");
    let run = t.path().join("run");
    cnerf().args(["train", a.to_str().unwrap(), "--out", run.to_str().unwrap(), "--steps", "20", "--config", cfg.to_str().unwrap()]).assert().success();
    cnerf().args(["train", a.to_str().unwrap(), "--out", run.to_str().unwrap(), "--steps", "35", "--config", cfg.to_str().unwrap(), "--resume"]).assert().success();
    assert_eq!(summary(&run)["steps"], 35);
}

#[test]
fn bad_inputs_fail_with_clear_messages() {
    let t = tempfile::tempdir().unwrap();
    let a = t.path().join("a");
    toy(&a, 16, 4);
    let cfg = t.path().join("bad.ron");
    std::fs::write(&cfg, "(\n  rays_per_batch: 64,\n  lr_volum: 0.1,\n)").unwrap();
    let out = cnerf().args(["train", a.to_str().unwrap(), "--out", t.path().join("r").to_str().unwrap(), "--config", cfg.to_str().unwrap()]).assert().failure();
    let err = String::from_utf8_lossy(&out.get_output().stderr).to_string();
    assert!(err.contains("bad.ron:3:") && err.contains("lr_volum"), "{err}");
    let out = cnerf().args(["fit", "--renderer", t.path().join("nope.safetensors").to_str().unwrap(), a.to_str().unwrap(), "--out", t.path().join("f").to_str().unwrap()]).assert().failure();
    assert!(String::from_utf8_lossy(&out.get_output().stderr).contains("nope.safetensors"));
    // --scene-box takes negative numbers as they are written, and names a malformed one
    let cfg = tiny_config(t.path(), "");
    let r = t.path().join("boxed");
    cnerf().args(["train", a.to_str().unwrap(), "--out", r.to_str().unwrap(), "--steps", "2", "--config", cfg.to_str().unwrap(), "--scene-box", "-0.6,-0.6,-0.5,0.6,0.6,0.5"]).assert().success();
    let (v, _) = cnerf::volume::load_volume_any(&r.join("volumes/a.safetensors")).unwrap();
    assert_eq!(v.scene_box(), cnerf::dataset::Aabb::new(glam::Vec3::new(-0.6, -0.6, -0.5), glam::Vec3::new(0.6, 0.6, 0.5)));
    let out = cnerf().args(["train", a.to_str().unwrap(), "--out", r.to_str().unwrap(), "--scene-box", "-1,-1,1"]).assert().failure();
    assert!(String::from_utf8_lossy(&out.get_output().stderr).contains("six"), "{}", String::from_utf8_lossy(&out.get_output().stderr));
}

/// Quality floor: a small synthetic scene, fixed seed, a few seconds of training in release.
/// A broken model (no density, wrong gradients, constant colour) stays far below the bound: the
/// best constant colour scores the PSNR printed below, and the bound is well above it.
#[test]
fn quality_floor_on_the_toy() {
    let t = tempfile::tempdir().unwrap();
    let a = t.path().join("a");
    toy(&a, 48, 40);
    let cfg = t.path().join("q.ron");
    std::fs::write(&cfg, "(stages: [(resolution: 16, until: Share(0.2)), (resolution: 32, until: Share(0.3)), (resolution: 64, until: Share(0.5))], rays_per_batch: 1024, eval_views: 3, eval_every_seconds: 1000.0, seed: 3)").unwrap();
    let run = t.path().join("run");
    cnerf().args(["train", a.to_str().unwrap(), "--out", run.to_str().unwrap(), "--steps", "600", "--config", cfg.to_str().unwrap()]).assert().success();
    let psnr = summary(&run)["scenes"][0]["final_test_psnr"].as_f64().unwrap();
    // baseline: the best constant image (mean colour of the test views) on white, in the blend the
    // run is scored in (the field's)
    let ds = cnerf::dataset::load(&a, &Default::default()).unwrap();
    let gts: Vec<Vec<[f32; 3]>> = ds.test.iter().map(|f| f.image.display(cnerf::math::blend::AlphaBlend::Srgb, [1.0; 3])).collect();
    let n = gts.iter().map(|g| g.len()).sum::<usize>() as f32;
    let mean: [f32; 3] = std::array::from_fn(|k| gts.iter().flatten().map(|p| p[k]).sum::<f32>() / n);
    let constant = gts.iter().map(|g| cnerf::metrics::psnr(g, &vec![mean; g.len()])).sum::<f64>() / gts.len() as f64;
    eprintln!("toy quality floor: trained {psnr:.2} dB, best constant image {constant:.2} dB");
    assert!(psnr > 27.0, "test PSNR {psnr:.2} dB is below the floor (constant image: {constant:.2} dB)");
    assert!(psnr > constant + 8.0);
}

/// Sparse training (only the bricks near occupied cells from 32^3 on) holds a fraction of the
/// dense training's memory and reaches the same test PSNR at equal steps (fixed seed, so both
/// runs see the same rays until the first pruning).
#[test]
fn sparse_training_matches_dense_at_equal_steps() {
    let t = tempfile::tempdir().unwrap();
    let a = t.path().join("a");
    toy(&a, 48, 40);
    let mut runs = vec![];
    for (name, sparse) in [("dense", "None"), ("sparse", "Some((from_resolution: 32, dilation: 1))")] {
        let cfg = t.path().join(format!("{name}.ron"));
        std::fs::write(&cfg, format!("(stages: [(resolution: 16, until: Share(0.2)), (resolution: 32, until: Share(0.3)), (resolution: 64, until: Share(0.5))], rays_per_batch: 1024, eval_views: 3, eval_every_seconds: 1000.0, seed: 3, sparse: {sparse})")).unwrap();
        let run = t.path().join(name);
        cnerf().args(["train", a.to_str().unwrap(), "--out", run.to_str().unwrap(), "--steps", "500", "--config", cfg.to_str().unwrap()]).assert().success();
        runs.push(summary(&run)["scenes"][0].clone());
    }
    let (d, s) = (&runs[0], &runs[1]);
    let kept = s["trained_bricks_kept"].as_f64().unwrap();
    let (pd, ps) = (d["final_test_psnr"].as_f64().unwrap(), s["final_test_psnr"].as_f64().unwrap());
    let (bd, bs) = (d["training_bytes"].as_f64().unwrap(), s["training_bytes"].as_f64().unwrap());
    eprintln!("toy at 64^3, 500 steps: dense {pd:.2} dB in {:.1} MB; sparse {ps:.2} dB in {:.1} MB ({:.1}% of the bricks)", bd / 1e6, bs / 1e6, kept * 100.0);
    assert_eq!(d["trained_bricks_kept"].as_f64().unwrap(), 1.0);
    assert!(kept < 0.7, "sparse training kept {:.1}% of the bricks", kept * 100.0);
    assert!(bs < 0.75 * bd, "sparse training holds {bs} bytes against dense {bd}");
    assert!(ps > pd - 0.3, "sparse {ps:.2} dB against dense {pd:.2} dB at equal steps");
    assert!(ps > 27.0, "sparse training below the toy's quality floor: {ps:.2} dB");
}

#[test]
fn ema_decay_keeps_the_running_average_and_leaves_training_unchanged() {
    // the same seed and steps with and without the average: the trajectory is the same, so the
    // kept volume and renderer differ only by the averaging, and both render the toy
    let t = tempfile::tempdir().unwrap();
    let a = t.path().join("a");
    toy(&a, 24, 12);
    let plain_cfg = tiny_config(t.path(), "");
    let ema_cfg = t.path().join("ema.ron");
    std::fs::write(&ema_cfg, std::fs::read_to_string(&plain_cfg).unwrap().replace("rays_per_batch", "ema_decay: Some(0.99), rays_per_batch")).unwrap();
    let (plain, ema) = (t.path().join("plain"), t.path().join("ema"));
    for (run, cfg) in [(&plain, &plain_cfg), (&ema, &ema_cfg)] {
        cnerf().args(["train", a.to_str().unwrap(), "--out", run.to_str().unwrap(), "--steps", "80", "--seed", "3", "--config", cfg.to_str().unwrap()]).assert().success();
    }
    for f in ["renderer.safetensors", "volumes/a.safetensors"] {
        assert_ne!(std::fs::read(plain.join(f)).unwrap(), std::fs::read(ema.join(f)).unwrap(), "{f}: the average is what the run keeps");
    }
    let psnr = |run: &Path| summary(run)["scenes"][0]["final_test_psnr"].as_f64().unwrap();
    let (p, e) = (psnr(&plain), psnr(&ema));
    assert!(e.is_finite() && (e - p).abs() < 2.0, "averaged {e} dB against {p} dB");
    // a decay outside (0, 1) is refused, naming the field
    let bad = t.path().join("bad.ron");
    std::fs::write(&bad, "(ema_decay: Some(1.0))").unwrap();
    let out = cnerf().args(["train", a.to_str().unwrap(), "--out", t.path().join("bad").to_str().unwrap(), "--steps", "5", "--config", bad.to_str().unwrap()]).assert().failure();
    let err = String::from_utf8_lossy(&out.get_output().stderr).into_owned();
    assert!(err.contains("ema_decay"), "{err}");
}
