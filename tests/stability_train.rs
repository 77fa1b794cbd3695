//! Training stability and "nothing lost" (issue 5, parts 2 and 4), against the release binary:
//! learning rates 100x too high, degenerate images (black, white, noise, empty scene), non-finite
//! EXR inputs, kill -9 during training then --resume, and a full disk.

mod common;

use assert_cmd::Command;
use cnerf::io::{write_exr, write_png, RgbaImage};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn cnerf() -> Command {
    Command::new(common::cnerf_bin())
}

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn toy(dir: &Path, size: u32, train: u32) {
    cnerf()
        .args(["synth", repo("scenes/toy.ron").to_str().unwrap(), "--out", dir.to_str().unwrap()])
        .args(["--width", &size.to_string(), "--height", &size.to_string(), "--train", &train.to_string(), "--val", "1", "--test", "2", "--spp", "1"])
        .assert()
        .success();
}

fn config(dir: &Path, body: &str) -> PathBuf {
    let p = dir.join("cfg.ron");
    std::fs::write(&p, format!("(stages: [(resolution: 16, until: Share(0.4)), (resolution: 24, until: Share(0.6))], rays_per_batch: 256, eval_views: 1, eval_every_seconds: 1000.0, {body})")).unwrap();
    p
}

/// Every file a run wrote loads (the loaders refuse non-finite or out-of-range values).
fn outputs_load(run: &Path) {
    let r = cnerf::renderer::load_renderer(&run.join("renderer.safetensors")).expect("renderer");
    assert!(r.is_finite());
    for e in std::fs::read_dir(run.join("volumes")).unwrap() {
        let (v, _) = cnerf::volume::load_volume(&e.unwrap().path()).expect("volume");
        assert!(v.is_finite());
    }
    checkpoint_is_complete(&run.join("checkpoint"));
}

/// `state.json` names a step directory holding a complete, loadable checkpoint.
fn checkpoint_is_complete(ck: &Path) -> serde_json::Value {
    let state: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(ck.join("state.json")).expect("state.json")).expect("state.json parses");
    let dir = ck.join(state["dir"].as_str().expect("state.json names its directory"));
    cnerf::renderer::load_renderer(&dir.join("renderer.safetensors")).expect("checkpoint renderer");
    cnerf::io::tensors::read_tensors(&dir.join("renderer_adam.safetensors")).expect("checkpoint renderer moments");
    for s in state["scenes"].as_array().unwrap() {
        let s = s.as_str().unwrap();
        cnerf::volume::load_volume(&dir.join(format!("{s}.safetensors"))).expect("checkpoint volume");
        cnerf::io::tensors::read_tensors(&dir.join(format!("{s}_adam.safetensors"))).expect("checkpoint moments");
    }
    state
}

fn rewrite_images(ds: &Path, f: impl Fn(usize, usize) -> [f32; 4]) {
    for split in ["train", "val", "test"] {
        for e in std::fs::read_dir(ds.join(split)).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "png") {
                let old = cnerf::io::read_png(&p).unwrap();
                let mut img = RgbaImage::new(old.width, old.height);
                for (i, px) in img.pixels.iter_mut().enumerate() {
                    *px = f(i, old.width);
                }
                write_png(&p, &img).unwrap();
            }
        }
    }
}

fn stderr_of(a: &assert_cmd::assert::Assert) -> String {
    String::from_utf8_lossy(&a.get_output().stderr).into_owned()
}

/// Learning rates 100x the defaults: the run either finishes with finite, loadable outputs or
/// stops with a "diverged" message, and then leaves the last good checkpoint loadable.
#[test]
fn learning_rates_100x_too_high() {
    let t = tempfile::tempdir().unwrap();
    let ds = t.path().join("toy");
    toy(&ds, 16, 6);
    let cfg = config(t.path(), "lr_volume: 5.0, lr_renderer: 0.3, checkpoint_every_seconds: 0.2");
    let run = t.path().join("run");
    let a = cnerf().args(["train", ds.to_str().unwrap(), "--out", run.to_str().unwrap(), "--steps", "200", "--config", cfg.to_str().unwrap()]).assert();
    let err = stderr_of(&a);
    if a.get_output().status.success() {
        eprintln!("lr x100: trained to the end");
        outputs_load(&run);
    } else {
        eprintln!("lr x100: stopped: {err}");
        assert!(err.contains("diverged"), "{err}");
        if run.join("checkpoint/state.json").is_file() {
            checkpoint_is_complete(&run.join("checkpoint"));
        }
    }
}

/// Learning rates so high that values leave the supported range within a few steps: training stops
/// with a "diverged" message naming the checkpoint that is kept, and writes no volume or renderer.
#[test]
fn absurd_learning_rates_stop_cleanly() {
    let t = tempfile::tempdir().unwrap();
    let ds = t.path().join("toy");
    toy(&ds, 16, 6);
    for (name, body) in [("volume", "lr_volume: 1e6"), ("renderer", "lr_renderer: 1e6")] {
        let cfg = config(t.path(), &format!("{body}, checkpoint_every_seconds: 0.0"));
        let run = t.path().join(format!("run_{name}"));
        let a = cnerf().args(["train", ds.to_str().unwrap(), "--out", run.to_str().unwrap(), "--steps", "300", "--config", cfg.to_str().unwrap()]).assert().failure();
        let err = stderr_of(&a);
        eprintln!("lr 1e6 ({name}): {}", err.trim());
        assert!(err.contains("diverged") && err.contains(&format!("lr_{name}")), "{err}");
        assert!(!run.join("renderer.safetensors").exists() && !run.join("volumes").exists() && !run.join("checkpoint/state.json").exists());
    }
}

/// All-black, all-white and pure-noise images, and an empty scene (alpha 0 everywhere): training
/// runs to the end and writes finite, loadable files.
#[test]
fn degenerate_images_train_cleanly() {
    let t = tempfile::tempdir().unwrap();
    let base = t.path().join("toy");
    toy(&base, 16, 6);
    let cfg = config(t.path(), "");
    type Pixel = fn(usize, usize) -> [f32; 4];
    let cases: [(&str, Pixel); 4] = [
        ("black", |_, _| [0.0, 0.0, 0.0, 1.0]),
        ("white", |_, _| [1.0, 1.0, 1.0, 1.0]),
        ("noise", |i, _| {
            let h = (i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 40;
            let c = |s: u64| ((h >> s) & 0xff) as f32 / 255.0;
            [c(0), c(8), c(16), 1.0]
        }),
        ("empty", |_, _| [0.0, 0.0, 0.0, 0.0]),
    ];
    for (name, f) in cases {
        let ds = t.path().join(name);
        copy_dir(&base, &ds);
        rewrite_images(&ds, f);
        let run = t.path().join(format!("run_{name}"));
        let a = cnerf().args(["train", ds.to_str().unwrap(), "--out", run.to_str().unwrap(), "--steps", "80", "--config", cfg.to_str().unwrap()]).assert();
        assert!(a.get_output().status.success(), "{name}: {}", stderr_of(&a));
        outputs_load(&run);
        if name == "empty" {
            // an empty scene renders as (almost) nothing
            let r = cnerf().args(["eval", run.to_str().unwrap()]).assert().success();
            let out = String::from_utf8_lossy(&r.get_output().stdout).into_owned();
            assert!(out.contains("PSNR"), "{out}");
        }
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

/// NaN or inf pixels in EXR inputs (either dialect): a clear error naming the file; nothing trained.
#[test]
fn non_finite_exr_pixels_are_refused() {
    let t = tempfile::tempdir().unwrap();
    for (k, bad) in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY].into_iter().enumerate() {
        // instant-ngp dialect
        let ds = t.path().join(format!("ngp{k}"));
        std::fs::create_dir_all(ds.join("images")).unwrap();
        let mut frames = vec![];
        for i in 0..3 {
            let mut img = RgbaImage::new(8, 8);
            img.pixels.iter_mut().for_each(|p| *p = [0.5, 0.25, 0.75, 1.0]);
            if i == 2 {
                img.pixels[17][1] = bad;
            }
            write_exr(&ds.join(format!("images/{i}.exr")), &img, None).unwrap();
            frames.push(format!("{{\"file_path\": \"images/{i}.exr\", \"transform_matrix\": [[1,0,0,0],[0,1,0,0],[0,0,1,{}],[0,0,0,1]]}}", 3 + i));
        }
        std::fs::write(ds.join("transforms.json"), format!("{{\"fl_x\": 8, \"w\": 8, \"h\": 8, \"frames\": [{}]}}", frames.join(","))).unwrap();
        let a = cnerf().args(["train", ds.to_str().unwrap(), "--out", t.path().join("r").to_str().unwrap(), "--steps", "5"]).assert().failure();
        let err = stderr_of(&a);
        assert!(err.contains("images/2.exr") && err.contains("non-finite"), "{err}");
        assert!(!t.path().join("r/renderer.safetensors").exists());
    }
    // NeRF-synthetic dialect pointing at an EXR
    let ds = t.path().join("toy");
    toy(&ds, 8, 2);
    let tj = ds.join("transforms_train.json");
    let text = std::fs::read_to_string(&tj).unwrap().replacen("./train/r_0\"", "./train/r_0.exr\"", 1);
    std::fs::write(&tj, text).unwrap();
    let mut img = RgbaImage::new(8, 8);
    img.pixels[3] = [f32::NAN, 0.0, 0.0, 1.0];
    write_exr(&ds.join("train/r_0.exr"), &img, None).unwrap();
    let a = cnerf().args(["train", ds.to_str().unwrap(), "--out", t.path().join("r2").to_str().unwrap(), "--steps", "5"]).assert().failure();
    let err = stderr_of(&a);
    assert!(err.contains("r_0.exr") && err.contains("non-finite"), "{err}");
}

/// kill -9 during training, several times at different moments (some during checkpoint writes),
/// then --resume: every time the checkpoint named by state.json is complete, and the resumed run
/// finishes with valid files.
#[test]
fn kill_9_then_resume_loses_nothing() {
    let t = tempfile::tempdir().unwrap();
    let ds = t.path().join("toy");
    toy(&ds, 16, 6);
    // checkpoints every 0.05 training seconds: kills often land inside a checkpoint write
    let cfg = config(t.path(), "checkpoint_every_seconds: 0.05");
    let run = t.path().join("run");
    let mut last_step = 0u64;
    for (round, delay_ms) in [0u64, 37, 113, 251].iter().enumerate() {
        let mut args: Vec<String> = vec!["train".into(), ds.display().to_string(), "--out".into(), run.display().to_string(), "--seconds".into(), "600".into(), "--config".into(), cfg.display().to_string()];
        if round > 0 {
            args.push("--resume".into());
        }
        let mut child = std::process::Command::new(common::cnerf_bin()).args(&args).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null()).spawn().unwrap();
        // wait for a checkpoint newer than the last one, then a little more, then SIGKILL
        let t0 = Instant::now();
        loop {
            let st = std::fs::read_to_string(run.join("checkpoint/state.json")).ok().and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok());
            if st.is_some_and(|s| s["step"].as_u64().unwrap_or(0) > last_step) {
                break;
            }
            assert!(t0.elapsed() < Duration::from_secs(120), "round {round}: no new checkpoint within 120 s");
            assert!(child.try_wait().unwrap().is_none(), "round {round}: training exited early");
            std::thread::sleep(Duration::from_millis(5));
        }
        std::thread::sleep(Duration::from_millis(*delay_ms));
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        let state = checkpoint_is_complete(&run.join("checkpoint"));
        let step = state["step"].as_u64().unwrap();
        assert!(step > last_step, "round {round}: checkpoint step {step} did not advance past {last_step}");
        last_step = step;
        // at most the named step directory (plus possibly one being written when killed)
        let dirs = std::fs::read_dir(run.join("checkpoint")).unwrap().filter(|e| e.as_ref().unwrap().path().is_dir()).count();
        assert!(dirs <= 2, "round {round}: {dirs} step directories left");
        eprintln!("kill -9 round {round}: killed {delay_ms} ms after a checkpoint; checkpoint at step {step} complete");
    }
    // resume to a budget a little past the checkpoint and finish
    let state = checkpoint_is_complete(&run.join("checkpoint"));
    let secs = state["seconds"].as_f64().unwrap() + 1.0;
    cnerf().args(["train", ds.to_str().unwrap(), "--out", run.to_str().unwrap(), "--seconds", &format!("{secs}"), "--config", cfg.to_str().unwrap(), "--resume"]).assert().success();
    outputs_load(&run);
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert!(summary["steps"].as_u64().unwrap() > last_step);
    assert!(std::fs::read_to_string(run.join("log.csv")).unwrap().lines().count() >= 2);
}

/// What a full-disk test can use here: a tiny tmpfs (root with mount rights), else a file-size
/// limit (`ulimit -f`, SIGXFSZ ignored: writes fail with EFBIG like a full disk).
enum Limit {
    Tmpfs(PathBuf),
    Ulimit,
}

fn try_tmpfs(dir: &Path, kib: u64) -> Option<PathBuf> {
    let m = dir.join("tiny");
    std::fs::create_dir_all(&m).ok()?;
    let ok = std::process::Command::new("mount").args(["-t", "tmpfs", "-o", &format!("size={kib}k"), "tmpfs", m.to_str()?]).stderr(std::process::Stdio::null()).status().ok()?.success();
    ok.then_some(m)
}

struct Unmount(PathBuf);
impl Drop for Unmount {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
    }
}

fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = vec![];
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.clone(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

/// A full disk while training writes: a clear error, and every file written earlier is intact
/// (byte for byte), with no temporary files left behind.
#[test]
fn full_disk_gives_an_error_and_keeps_earlier_files() {
    let t = tempfile::tempdir().unwrap();
    let ds = t.path().join("toy");
    toy(&ds, 16, 6);
    let cfg = t.path().join("c.ron");
    std::fs::write(&cfg, "(stages: [(resolution: 16, until: Share(1.0))], rays_per_batch: 128, eval_views: 1, eval_every_seconds: 1000.0, checkpoint_every_seconds: 0.0)").unwrap();
    // CNERF_FULL_DISK=ulimit forces the fallback (to test it where mounting works)
    let force_ulimit = std::env::var("CNERF_FULL_DISK").as_deref() == Ok("ulimit");
    let limit = match if force_ulimit { None } else { try_tmpfs(t.path(), 6 * 1024) } {
        Some(m) => Limit::Tmpfs(m),
        None if std::process::Command::new("bash").arg("-c").arg("ulimit -f 64").status().is_ok_and(|s| s.success()) => Limit::Ulimit,
        None => {
            eprintln!("SKIPPED: full-disk test: cannot mount a tmpfs and no bash for ulimit -f");
            return;
        }
    };
    let (run, _guard) = match &limit {
        Limit::Tmpfs(m) => (m.join("run"), Some(Unmount(m.clone()))),
        Limit::Ulimit => (t.path().join("run"), None),
    };
    // a first run that fits
    cnerf().args(["train", ds.to_str().unwrap(), "--out", run.to_str().unwrap(), "--steps", "10", "--config", cfg.to_str().unwrap()]).assert().success();
    outputs_load(&run);
    let before = snapshot(&run);
    // now the disk is full (or files may not grow): resume, train more, try to write
    let a = match &limit {
        Limit::Tmpfs(m) => {
            // leave about 100 KiB free
            let free = fs_free(m);
            std::fs::write(m.join("filler"), vec![0u8; free.saturating_sub(100 * 1024) as usize]).unwrap();
            cnerf().args(["train", ds.to_str().unwrap(), "--out", run.to_str().unwrap(), "--steps", "20", "--config", cfg.to_str().unwrap(), "--resume"]).assert().failure()
        }
        Limit::Ulimit => {
            let script = format!("trap '' XFSZ; ulimit -f 64; exec {} train {} --out {} --steps 20 --config {} --resume", common::cnerf_bin().display(), ds.display(), run.display(), cfg.display());
            Command::new("bash").arg("-c").arg(script).assert().failure()
        }
    };
    let err = stderr_of(&a);
    eprintln!("full disk ({}): {}", if matches!(limit, Limit::Tmpfs(_)) { "tmpfs" } else { "ulimit -f" }, err.trim());
    assert!(err.contains("No space left on device") || err.contains("File too large"), "{err}");
    let after: Vec<(PathBuf, Vec<u8>)> = snapshot(&run);
    assert_eq!(before.len(), after.len(), "files appeared or vanished: {:?}", after.iter().map(|f| &f.0).collect::<Vec<_>>());
    for ((p, a), (q, b)) in before.iter().zip(&after) {
        assert_eq!(p, q);
        if p.ends_with("log.csv") {
            // the evaluation before the failed checkpoint may append rows (atomically)
            assert!(b.starts_with(a), "log.csv lost rows");
        } else {
            assert!(a == b, "{} changed", p.display());
        }
    }
    outputs_load(&run);
}

fn fs_free(p: &Path) -> u64 {
    let out = std::process::Command::new("df").args(["-k", "--output=avail"]).arg(p).output().unwrap();
    String::from_utf8_lossy(&out.stdout).lines().nth(1).unwrap().trim().parse::<u64>().unwrap() * 1024
}
