//! `cnerf export mesh | points` from the CLI on a tiny trained run: the files are written in each
//! format, the Chamfer distance against the scene's exact surface is printed, moving the vertices
//! to ray opacity 0.1 (the default) does not raise it over the level set's, and `--seen` (cull what
//! no training camera saw) lowers it without losing the seen surface.

mod common;

use assert_cmd::Command;
use std::path::Path;

fn run(args: &[&str]) -> String {
    let out = Command::new(common::cnerf_bin()).args(args).assert().success();
    String::from_utf8_lossy(&out.get_output().stdout).to_string()
}

/// `(mean, mesh->truth, truth->mesh)` in voxels from the `chamfer against ...` line.
fn chamfer(text: &str) -> (f64, f64, f64) {
    let line = text.lines().find(|l| l.starts_with("chamfer against")).unwrap_or_else(|| panic!("no chamfer line in {text}"));
    let num = |key: &str| -> f64 {
        let rest = &line[line.find(key).unwrap_or_else(|| panic!("no `{key}` in {line}")) + key.len()..];
        rest.trim_start().split(|c: char| !(c.is_ascii_digit() || c == '.')).next().unwrap().parse().unwrap()
    };
    (num("mean"), num("mesh->truth"), num("truth->mesh"))
}

#[test]
fn export_writes_meshes_and_seen_culling_lowers_the_chamfer_distance() {
    let t = tempfile::tempdir().unwrap();
    let data = t.path().join("toy");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/toy.ron");
    run(&["synth", scene.to_str().unwrap(), "--out", data.to_str().unwrap(), "--width", "48", "--height", "48", "--train", "40", "--val", "1", "--test", "2"]);
    let cfg = t.path().join("c.ron");
    std::fs::write(&cfg, "(stages: [(resolution: 16, until: Share(0.2)), (resolution: 32, until: Share(0.3)), (resolution: 64, until: Share(0.5))], eval_views: 2, eval_every_seconds: 1000.0, seed: 5)").unwrap();
    let out = t.path().join("run");
    run(&["train", data.to_str().unwrap(), "--out", out.to_str().unwrap(), "--steps", "800", "--config", cfg.to_str().unwrap()]);
    let (o, truth) = (out.to_str().unwrap(), scene.to_str().unwrap());
    let plain = t.path().join("toy.ply");
    let text = run(&["export", "mesh", o, "--out", plain.to_str().unwrap(), "--truth", truth]);
    let all = chamfer(&text);
    assert!(text.contains("moved") && text.contains("to ray opacity 0.1"), "{text}");
    // the vertices moved to ray opacity 0.1 (the default) against the level set itself
    let level_file = t.path().join("toy_level.ply");
    let at_level = chamfer(&run(&["export", "mesh", o, "--out", level_file.to_str().unwrap(), "--truth", truth, "--at-level"]));
    eprintln!("chamfer (mean, mesh->truth, truth->mesh) in voxels: ray opacity 0.1 {all:?}, level set {at_level:?}");
    assert!(all.0 < at_level.0, "moving to ray opacity 0.1 raised the Chamfer mean: {all:?} vs {at_level:?} on the level set");
    for bad in [["--ray-opacity", "1.5"], ["--ray-opacity", "0"]] {
        let e = Command::new(common::cnerf_bin()).args(["export", "mesh", o, "--out", t.path().join("bad.ply").to_str().unwrap()]).args(bad).assert().failure();
        assert!(String::from_utf8_lossy(&e.get_output().stderr).contains("--ray-opacity must be strictly between 0 and 1"));
    }
    assert!(!t.path().join("bad.ply").exists());
    let seen_file = t.path().join("toy_seen.obj");
    let text = run(&["export", "mesh", o, "--out", seen_file.to_str().unwrap(), "--truth", truth, "--seen", "--seen-tolerance", "0.5"]);
    assert!(text.contains("triangles no training camera saw"), "{text}");
    assert!(text.contains("chamfer against the part of the truth the cameras saw"), "{text}");
    let seen = chamfer(&text);
    assert!(seen.0 <= all.0 + 1e-3, "--seen must not raise the Chamfer mean: {seen:?} vs {all:?}");
    assert!(seen.2 <= all.2 + 0.05, "--seen dropped surface the cameras saw (truth->mesh): {seen:?} vs {all:?}");
    assert!(all.0 < 3.0, "the toy's mesh should lie within a few voxels of its surface: {all:?}");
    let glb = t.path().join("toy.glb");
    run(&["export", "mesh", o, "--out", glb.to_str().unwrap()]);
    let pts = t.path().join("toy_points.ply");
    run(&["export", "points", o, "--out", pts.to_str().unwrap()]);
    for f in [&plain, &seen_file, &glb, &pts] {
        assert!(std::fs::metadata(f).unwrap().len() > 1000, "{} is nearly empty", f.display());
    }
    assert!(std::fs::read(&glb).unwrap().starts_with(b"glTF"));
    // --seen on a bare volume file without a dataset on record is refused with what to pass
    let vol = out.join("volumes/toy.safetensors");
    let copy = t.path().join("loose.safetensors");
    std::fs::copy(&vol, &copy).unwrap();
    let r = out.join("renderer.safetensors");
    let e = Command::new(common::cnerf_bin()).args(["export", "mesh", copy.to_str().unwrap(), "--renderer", r.to_str().unwrap(), "--out", t.path().join("x.ply").to_str().unwrap(), "--seen"]).assert().failure();
    let err = String::from_utf8_lossy(&e.get_output().stderr).to_string();
    assert!(err.contains("--cameras"), "{err}");
}
