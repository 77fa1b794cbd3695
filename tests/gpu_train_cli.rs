//! Training, fitting and rendering end to end on wgpu (llvmpipe in CI): the loss curve of a short
//! coarse-to-fine run against the CPU's, and the CLI with `--backend wgpu|auto`.
//!
//! Loss-curve tolerance: both backends train on the same rays (the CPU's generator); they differ
//! only by f32 rounding (sums in another order), which training amplifies slowly. Over 300 steps
//! (16^3 then 32^3, occupancy refreshes, one upsampling) every 20-step window of the training MSE
//! agrees within 1% relative (measured on llvmpipe: 0.02-0.11%), and the final test PSNR within 0.05 dB.

mod common;

use assert_cmd::Command;
use cnerf::backend::wgpu::test_context;
use cnerf::backend::Backend;
use cnerf::train::trainer::train_on;
use cnerf::train::{Budget, RendererSource, TrainConfig, TrainJob};
use std::path::{Path, PathBuf};

fn cnerf() -> Command {
    let mut c = Command::new(common::cnerf_bin());
    c.env("XDG_RUNTIME_DIR", std::env::temp_dir());
    c
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

fn toy(root: &Path) -> PathBuf {
    let data = root.join("toyds");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/toy.ron");
    cnerf().args(["synth", s(&scene), "--out", s(&data), "--train", "8", "--val", "1", "--test", "2", "--width", "24", "--height", "24"]).assert().success();
    data
}

const TINY: &str = "(stages: [(resolution: 16, until: Share(0.4)), (resolution: 32, until: Share(0.6))], rays_per_batch: 256, eval_views: 1, eval_every_seconds: 1e9, eval_at_seconds: [], checkpoint_every_seconds: 0.0)";

#[test]
fn loss_curve_matches_cpu() {
    let Some(ctx) = test_context("loss curve") else { return };
    let dir = tempfile::tempdir().unwrap();
    let data = toy(dir.path());
    loss_curves_agree(ctx, dir.path(), &data, "toy", TINY);
}

#[test]
fn loss_curve_of_a_contracted_scene_with_colour_corrections_matches_cpu() {
    // opaque images whose exposure varies: the volume is contracted (shell, sky sample, shell
    // penalty, the occupancy's shell scaling) and each image's colour correction is learned, as an
    // unbounded capture trains
    let Some(ctx) = test_context("contracted loss curve") else { return };
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("garden");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/garden_synth_exposure.ron");
    cnerf().args(["synth", s(&scene), "--out", s(&data), "--train", "10", "--val", "1", "--test", "1", "--width", "24", "--height", "24", "--spp", "1"]).assert().success();
    // (the shell penalty weighted by coverage is CPU-only: both backends apply it unweighted, gated on the sky)
    let cfg = format!("{}, colour_correction: Some(()), shell_opacity_cameras: 0)", TINY.trim_end_matches(')'));
    let (cpu, gpu) = loss_curves_agree(ctx, dir.path(), &data, "garden", &cfg);
    // the hemisphere rig leaves the shell overhead unseen: there is something to empty
    assert!(cpu > 1000 && gpu == cpu, "{cpu} {gpu}");
}

/// 300 steps of `config` on `data` on the CPU and on wgpu: every 20-step window of the training
/// MSE within 1 %, the final test PSNR within 0.05 dB.
/// Returns the vertices each run emptied at the end (CPU, wgpu).
fn loss_curves_agree(ctx: std::sync::Arc<cnerf::backend::wgpu::GpuContext>, root: &Path, data: &Path, name: &str, config: &str) -> (usize, usize) {
    let ds = cnerf::dataset::load(data, &Default::default()).unwrap();
    let cfg: TrainConfig = ron::from_str(config).unwrap();
    let run = |backend: &Backend, out: &str| {
        let job = TrainJob { scenes: vec![(name.into(), ds.clone())], config: cfg.clone(), budget: Budget::Steps(300), renderer: RendererSource::New, out: root.join(out), resume: false, progress: false, init_volumes: vec![] };
        train_on(job, backend).expect("train")
    };
    let cpu = run(&Backend::Cpu, "cpu");
    let gpu = run(&Backend::Wgpu(ctx), "gpu");
    assert_eq!(cpu.step_mse.len(), 300);
    assert_eq!(gpu.step_mse.len(), 300);
    let mut worst = 0.0f64;
    for (w, (a, b)) in cpu.step_mse.chunks(20).zip(gpu.step_mse.chunks(20)).enumerate() {
        let (ma, mb) = (a.iter().sum::<f64>() / 20.0, b.iter().sum::<f64>() / 20.0);
        let rel = (ma - mb).abs() / ma;
        println!("steps {:3}..{:3}: cpu mse {ma:.6} wgpu {mb:.6} ({:.2}%)", w * 20, w * 20 + 20, rel * 100.0);
        worst = worst.max(rel);
    }
    let (pa, pb) = (cpu.scenes[0].final_test_psnr, gpu.scenes[0].final_test_psnr);
    println!("final test PSNR cpu {pa:.3} dB, wgpu {pb:.3} dB; worst window {:.2}%", worst * 100.0);
    assert!(worst <= 0.01, "loss curves differ by {:.2}% in a window", worst * 100.0);
    assert!((pa - pb).abs() <= 0.05, "final PSNR cpu {pa} vs wgpu {pb}");
    assert!(cpu.step_mse[290..].iter().sum::<f64>() < 0.5 * cpu.step_mse[..10].iter().sum::<f64>(), "the run must learn something");
    // the end-of-run emptying of what fewer than 2 cameras see changed the same vertices on the
    // device's dense copy as on the host's (both grids dense at 32^3)
    let (ea, eb) = (cpu.scenes[0].unseen_vertices_emptied, gpu.scenes[0].unseen_vertices_emptied);
    println!("unseen vertices emptied: cpu {ea}, wgpu {eb}");
    assert_eq!(ea, eb);
    (ea, eb)
}

#[test]
fn cli_train_fit_render_on_wgpu() {
    if test_context("cli train/fit/render --backend wgpu").is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let data = toy(root);
    let cfg = root.join("tiny.ron");
    std::fs::write(&cfg, TINY).unwrap();
    let run = root.join("run");
    let a = cnerf().args(["train", s(&data), "--out", s(&run), "--steps", "60", "--config", s(&cfg), "--backend", "wgpu"]).assert().success();
    let out = String::from_utf8_lossy(&a.get_output().stdout).into_owned();
    assert!(out.contains("backend wgpu:"), "{out}");
    for f in ["renderer.safetensors", "volumes/toyds.safetensors", "summary.json", "log.csv"] {
        assert!(run.join(f).is_file(), "{f} missing");
    }
    let fit = root.join("fit");
    cnerf()
        .args(["fit", "--renderer", s(&run.join("renderer.safetensors")), s(&data), "--out", s(&fit), "--steps", "30", "--config", s(&cfg), "--backend", "wgpu"])
        .assert()
        .success();
    assert!(fit.join("volumes/toyds.safetensors").is_file());
    // resume on the device from the checkpoint the first run left
    cnerf().args(["train", s(&data), "--out", s(&run), "--steps", "90", "--config", s(&cfg), "--backend", "wgpu", "--resume"]).assert().success();
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps"], 90, "{summary}");
    assert_eq!(summary["scenes"][0]["resolution"], 32);
    // the same run rendered on both backends gives the same pictures
    let (rc, rg) = (root.join("render_cpu"), root.join("render_gpu"));
    cnerf().args(["render", s(&run), "--out", s(&rc), "--backend", "cpu"]).assert().success();
    cnerf().args(["render", s(&run), "--out", s(&rg), "--backend", "wgpu"]).assert().success();
    let mut views = 0;
    for e in std::fs::read_dir(rc.join("toyds")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "exr") {
            let a = cnerf::io::read_exr(&p).unwrap();
            let b = cnerf::io::read_exr(&rg.join("toyds").join(p.file_name().unwrap())).unwrap();
            let d = a.rgba.pixels.iter().flatten().zip(b.rgba.pixels.iter().flatten()).fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
            assert!(d <= 1e-3, "{}: cpu and wgpu renders differ by {d}", p.display());
            views += 1;
        }
    }
    assert_eq!(views, 2);
}

#[test]
fn no_adapter_is_a_clear_error_and_auto_falls_back() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let data = toy(root);
    let cfg = root.join("tiny.ron");
    std::fs::write(&cfg, TINY).unwrap();
    // WGPU_BACKEND=gl names a backend this build does not include: no adapter at all
    let a = cnerf().env("WGPU_BACKEND", "gl").args(["train", s(&data), "--out", s(&root.join("r1")), "--steps", "5", "--config", s(&cfg), "--backend", "wgpu"]).assert().failure();
    let err = String::from_utf8_lossy(&a.get_output().stderr).into_owned();
    assert!(err.contains("no wgpu adapter found") && err.contains("--backend cpu"), "{err}");
    cnerf().env("WGPU_BACKEND", "gl").args(["train", s(&data), "--out", s(&root.join("r2")), "--steps", "5", "--config", s(&cfg), "--backend", "auto"]).assert().success();
    let a = cnerf().env("WGPU_BACKEND", "gl").args(["info", "--backends"]).assert().success();
    let out = String::from_utf8_lossy(&a.get_output().stdout).into_owned();
    assert!(out.contains("no adapter found") && out.contains("--backend auto -> cpu"), "{out}");
}

#[test]
fn edit_renders_on_wgpu_match_the_cpu() {
    if test_context("cnerf edit --backend wgpu").is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let data = toy(root);
    let cfg = root.join("tiny.ron");
    std::fs::write(&cfg, TINY).unwrap();
    let run = root.join("run");
    cnerf().args(["train", s(&data), "--out", s(&run), "--steps", "40", "--config", s(&cfg)]).assert().success();
    for backend in ["cpu", "wgpu"] {
        let script = root.join(format!("edit_{backend}.ron"));
        std::fs::write(
            &script,
            format!(
                r#"Edit(renderer: "run/renderer.safetensors", inputs: {{ "toy": File("run/volumes/toyds.safetensors") }},
                    operations: [Copy(volume: "toy", region: Sphere(center: (0.0, 0.0, 0.1), radius: 0.15), to: [(translate: (0.15, 0.0, 0.0))])],
                    renders: [(volumes: ["toy"], out: "out_{backend}", views: Orbit(views: 2, width: 24, height: 20))])"#
            ),
        )
        .unwrap();
        let a = cnerf().args(["edit", s(&script), "--backend", backend]).assert().success();
        if backend == "wgpu" {
            assert!(String::from_utf8_lossy(&a.get_output().stdout).contains("backend wgpu:"));
        }
    }
    for v in ["orbit_000", "orbit_001"] {
        let a = cnerf::io::read_exr(&root.join(format!("out_cpu/{v}.exr"))).unwrap();
        let b = cnerf::io::read_exr(&root.join(format!("out_wgpu/{v}.exr"))).unwrap();
        let d = a.rgba.pixels.iter().flatten().zip(b.rgba.pixels.iter().flatten()).fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
        assert!(d <= 1e-3, "{v}: cpu and wgpu edit renders differ by {d}");
    }
}

#[test]
fn ema_decay_is_refused_on_wgpu_before_anything_is_written() {
    if test_context("ema_decay on wgpu").is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let data = toy(root);
    let cfg = root.join("ema.ron");
    std::fs::write(&cfg, TINY.replace("rays_per_batch", "ema_decay: Some(0.99), rays_per_batch")).unwrap();
    let run = root.join("run");
    let a = cnerf().args(["train", s(&data), "--out", s(&run), "--steps", "10", "--config", s(&cfg), "--backend", "wgpu"]).assert().failure();
    let err = String::from_utf8_lossy(&a.get_output().stderr).into_owned();
    assert!(err.contains("ema_decay: the CPU backend only"), "{err}");
    assert!(!run.join("volumes").exists() && !run.join("renderer.safetensors").exists());
}
