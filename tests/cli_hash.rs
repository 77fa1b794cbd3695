//! The hash-grid encoding end to end: `train --encoding hash` on the toy clears a quality floor,
//! writes a hash-grid file that `eval` reads, resumes from its checkpoint, bakes into a feature
//! volume (`convert --to volume`) that renders within a bound of the hash scene (and, baked coarse,
//! is improved by `--refine`), and is refused
//! on wgpu and by edits with errors that say what to do.

mod common;

use assert_cmd::Command;
use common::{eval_psnr, run_ok as run};
use std::path::Path;

fn cnerf() -> Command {
    Command::new(common::cnerf_bin())
}

#[test]
fn hash_grid_trains_evaluates_resumes_and_bakes() {
    let t = tempfile::tempdir().unwrap();
    let data = t.path().join("toy");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/toy.ron");
    run(&["synth", scene.to_str().unwrap(), "--out", data.to_str().unwrap(), "--width", "48", "--height", "48", "--train", "40", "--val", "1", "--test", "3"]);
    let cfg = t.path().join("h.ron");
    std::fs::write(
        &cfg,
        "(encoding: Hash(levels: 8, table_size_log2: 14, features_per_level: 2, base_resolution: 8, max_resolution: 96), stages: [(resolution: 16, until: Share(0.2)), (resolution: 32, until: Share(0.3)), (resolution: 64, until: Share(0.5))], rays_per_batch: 1024, eval_views: 3, eval_every_seconds: 1000.0, seed: 3)",
    )
    .unwrap();
    let out = t.path().join("run");
    let text = run(&["train", data.to_str().unwrap(), "--out", out.to_str().unwrap(), "--steps", "600", "--config", cfg.to_str().unwrap()]);
    assert!(text.contains("hash grid"), "{text}");
    let vol = out.join("volumes/toy.safetensors");
    assert!(cnerf::volume::is_hash_grid_file(&vol));
    let (g, _, march) = cnerf::volume::load_hash_grid(&vol, cnerf::renderer::FEATURES).unwrap();
    assert_eq!((g.active, march), (8, 64), "every level read at the last stage, marched at its resolution");
    // quality floor on held-out views, through `eval` (which reads the hash file)
    let psnr = eval_psnr(&run(&["eval", out.to_str().unwrap()]));
    assert!(psnr > 24.0, "hash grid on the toy: {psnr:.2} dB");
    // resume continues from the checkpoint (its table and moments)
    run(&["train", data.to_str().unwrap(), "--out", out.to_str().unwrap(), "--steps", "650", "--config", cfg.to_str().unwrap(), "--resume"]);
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["steps"].as_u64(), Some(650));
    let after = eval_psnr(&run(&["eval", out.to_str().unwrap()]));
    assert!(after > psnr - 1.0, "resumed run fell from {psnr:.2} to {after:.2} dB");
    // compare: one plot and a table naming the run (the run logs only at its end, which a fast
    // machine reaches within a second, so the empty column is at 1 ms)
    let cmp = t.path().join("cmp");
    let text = run(&["compare", out.to_str().unwrap(), "--out", cmp.to_str().unwrap(), "--at", "0.001,1000"]);
    let row = text.lines().filter(|l| l.starts_with("| run |")).nth(1).unwrap_or_else(|| panic!("no row for the run in {text}"));
    assert!(row.contains("| — |") && row.contains(" dB |"), "nothing logged by 1 ms, the final PSNR by 1000 s: {row}");
    assert!(cmp.join("psnr_vs_time.png").exists() && cmp.join("compare.md").exists());
    // bake into a volume the same renderer renders; scored like any volume
    let renderer = out.join("renderer.safetensors");
    let baked = t.path().join("baked.safetensors");
    let text = run(&["convert", vol.to_str().unwrap(), "--renderer", renderer.to_str().unwrap(), "--to", "volume", "--resolution", "96", "--out", baked.to_str().unwrap()]);
    assert!(text.contains("baked at 96^3"), "{text}");
    let (v, _) = cnerf::volume::load_volume(&baked).unwrap();
    assert_eq!(v.res, 96);
    let baked_psnr = eval_psnr(&run(&["eval", baked.to_str().unwrap(), "--renderer", renderer.to_str().unwrap(), "--data", data.to_str().unwrap(), "--out", t.path().join("ev").to_str().unwrap()]));
    assert!(baked_psnr > after - 2.0, "baked {baked_psnr:.2} dB vs hash {after:.2} dB");
    // a coarse bake loses detail; refining it against the hash scene's renders (the run's dataset,
    // found through its summary.json) gets some of it back
    let coarse = t.path().join("coarse.safetensors");
    run(&["convert", vol.to_str().unwrap(), "--renderer", renderer.to_str().unwrap(), "--to", "volume", "--resolution", "24", "--out", coarse.to_str().unwrap()]);
    let refined = t.path().join("refined.safetensors");
    let text = run(&["convert", vol.to_str().unwrap(), "--renderer", renderer.to_str().unwrap(), "--to", "volume", "--resolution", "24", "--refine", "4", "--out", refined.to_str().unwrap()]);
    assert!(text.contains("refined for") && text.contains("40 training views"), "{text}");
    assert!(t.path().join("refined.safetensors.refine/log.csv").is_file(), "the fit's log is kept beside the output");
    let score = |f: &Path| eval_psnr(&run(&["eval", f.to_str().unwrap(), "--renderer", renderer.to_str().unwrap(), "--data", data.to_str().unwrap(), "--out", t.path().join("ev").to_str().unwrap()]));
    let (c, r) = (score(&coarse), score(&refined));
    assert!(r > c + 0.1, "refining the 24^3 bake: {c:.2} -> {r:.2} dB");
    // without a run directory to find the cameras in, --refine asks for them
    let loose = t.path().join("loose.safetensors");
    std::fs::copy(&vol, &loose).unwrap();
    let e = cnerf().args(["convert", loose.to_str().unwrap(), "--renderer", renderer.to_str().unwrap(), "--to", "volume", "--refine", "1", "--out", t.path().join("x.safetensors").to_str().unwrap()]).assert().failure();
    let err = String::from_utf8_lossy(&e.get_output().stderr).to_string();
    assert!(err.contains("--cameras"), "{err}");
    // an edit reading the hash file is told to bake it first
    let script = t.path().join("e.ron");
    std::fs::write(&script, format!("Edit(renderer: {renderer:?}, inputs: {{ \"t\": File({vol:?}) }}, operations: [], outputs: [(volume: \"t\", file: {:?})])", t.path().join("o.safetensors"))).unwrap();
    let e = cnerf().args(["edit", script.to_str().unwrap()]).assert().failure();
    let err = String::from_utf8_lossy(&e.get_output().stderr).to_string();
    assert!(err.contains("hash-grid scene") && err.contains("cnerf convert"), "{err}");
}

#[test]
fn a_hash_spec_that_does_not_fill_the_features_is_refused() {
    let t = tempfile::tempdir().unwrap();
    let cfg = t.path().join("h.ron");
    std::fs::write(&cfg, "(encoding: Hash(levels: 4, table_size_log2: 14, features_per_level: 2, base_resolution: 8, max_resolution: 64))").unwrap();
    let e = cnerf().args(["train", t.path().to_str().unwrap(), "--out", t.path().join("r").to_str().unwrap(), "--steps", "1", "--config", cfg.to_str().unwrap()]).assert().failure();
    let err = String::from_utf8_lossy(&e.get_output().stderr).to_string();
    assert!(err.contains("levels × features_per_level") && err.contains("4 × 2"), "{err}");
}

/// The NeRF baseline trains through the same loop (a short run learns something), writes its MLP,
/// and is refused, saying why, by `fit` and by commands that read volumes.
#[test]
fn nerf_baseline_trains_and_is_refused_where_it_cannot_go() {
    let t = tempfile::tempdir().unwrap();
    let data = t.path().join("toy");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/toy.ron");
    run(&["synth", scene.to_str().unwrap(), "--out", data.to_str().unwrap(), "--width", "24", "--height", "24", "--train", "12", "--val", "1", "--test", "2"]);
    let cfg = t.path().join("n.ron");
    std::fs::write(&cfg, "(encoding: Nerf(frequencies: 4, width: 32, depth: 2), stages: [(resolution: 16, until: Share(1.0))], rays_per_batch: 256, eval_views: 2, eval_every_seconds: 1000.0, occupancy_warmup: 10, seed: 2, lr_nerf: 0.005)").unwrap();
    let out = t.path().join("run");
    let text = run(&["train", data.to_str().unwrap(), "--out", out.to_str().unwrap(), "--steps", "150", "--config", cfg.to_str().unwrap()]);
    assert!(text.contains("NeRF MLP"), "{text}");
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let log = s["log"].as_array().unwrap();
    let loss = |r: &serde_json::Value| r["train_loss"].as_f64().unwrap();
    let psnr = s["scenes"][0]["final_test_psnr"].as_f64().unwrap();
    // one step scores 18.6 dB here (an empty scene on white); 150 steps reached 23.4 dB
    assert!(psnr > 21.0 && loss(log.last().unwrap()).is_finite(), "NeRF baseline after 150 steps: {psnr:.2} dB");
    let vol = out.join("volumes/toy.safetensors");
    let f = cnerf::volume::load_nerf_field(&vol).unwrap();
    assert_eq!(f.params.len(), f.spec.params(cnerf::renderer::FEATURES));
    // fit: refused, saying why
    let e = cnerf().args(["fit", "--renderer", out.join("renderer.safetensors").to_str().unwrap(), data.to_str().unwrap(), "--out", t.path().join("f").to_str().unwrap(), "--steps", "2", "--config", cfg.to_str().unwrap()]).assert().failure();
    let err = String::from_utf8_lossy(&e.get_output().stderr).to_string();
    assert!(err.contains("cannot be fitted") && err.contains("baseline"), "{err}");
    // eval / render read volumes: the file says what it is
    let e = cnerf().args(["eval", out.to_str().unwrap()]).assert().failure();
    let err = String::from_utf8_lossy(&e.get_output().stderr).to_string();
    assert!(err.contains("NeRF-baseline scene") && err.contains("cannot be rendered"), "{err}");
}
