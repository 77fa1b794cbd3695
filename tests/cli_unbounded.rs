//! Unbounded scenes end to end: an opaque synthetic garden trains with its contracted shell by
//! default (`--space auto`), beats the box alone on held-out views, writes a contracted volume that
//! render, eval and floaters read, and an edit reaching into the shell is refused.

use assert_cmd::Command;
use std::path::Path;

fn cnerf(args: &[&str]) -> String {
    let out = Command::cargo_bin("cnerf").unwrap().args(args).assert().success();
    String::from_utf8_lossy(&out.get_output().stdout).to_string()
}

/// The mean PSNR of a `cnerf eval` report.
fn eval_psnr(run: &Path) -> f64 {
    let text = cnerf(&["eval", run.to_str().unwrap()]);
    let line = text.lines().find(|l| l.starts_with("PSNR")).unwrap_or_else(|| panic!("no PSNR line in {text}"));
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

#[test]
fn an_opaque_scene_trains_contracted_and_beats_the_box() {
    let d = tempfile::tempdir().unwrap();
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/garden_synth.ron");
    let data = d.path().join("garden");
    cnerf(&["synth", scene.to_str().unwrap(), "--out", data.to_str().unwrap(), "--train", "24", "--val", "1", "--test", "3", "--width", "40", "--height", "40", "--spp", "1"]);
    let cfg = d.path().join("c.ron");
    std::fs::write(&cfg, "(stages: [(resolution: 32, until: Share(0.3)), (resolution: 64, until: Share(0.7))], rays_per_batch: 1024, eval_views: 3)").unwrap();
    let mut psnr = vec![];
    for space in ["auto", "box"] {
        let run = d.path().join(space);
        cnerf(&["train", data.to_str().unwrap(), "--steps", "600", "--config", cfg.to_str().unwrap(), "--space", space, "--out", run.to_str().unwrap()]);
        psnr.push(eval_psnr(&run));
    }
    let (contracted, boxed) = (psnr[0], psnr[1]);
    assert!(contracted > boxed + 2.0 && contracted > 15.0, "contracted {contracted:.2} dB vs box {boxed:.2} dB");
    // the volume file says what it spans
    let vol = d.path().join("auto/volumes/garden_synth.safetensors");
    let vol = if vol.exists() { vol } else { std::fs::read_dir(d.path().join("auto/volumes")).unwrap().next().unwrap().unwrap().path() };
    let (v, _) = cnerf::volume::load_volume(&vol).unwrap();
    assert_eq!(v.space, cnerf::volume::VolumeSpace::Contracted { shell: 1.0 });
    assert_eq!((v.scene_box.min.to_array(), v.scene_box.max.to_array()), ([-2.0; 3], [2.0; 3]), "the grid spans the outer box");
    // the hemisphere rig looks down: the shell overhead, which no camera sees, was emptied at the
    // end (`coverage_min_cameras`), and the zenith's outer vertex holds the renderer's empty feature
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(d.path().join("auto/summary.json")).unwrap()).unwrap();
    let emptied = summary["scenes"][0]["unseen_vertices_emptied"].as_u64().unwrap();
    assert!(emptied > 1000, "{summary}");
    let renderer = cnerf::renderer::load_renderer(&d.path().join("auto/renderer.safetensors")).unwrap();
    let empty = cnerf::renderer::empty::empty_feature(&renderer).feature;
    let r = v.res;
    let zenith = &v.data[cnerf::volume::vertex_index(r, v.channels, r / 2, r / 2, r - 1, 0)..][..v.channels];
    assert_eq!(zenith, empty.as_slice());
    // floaters: the views move out to 1.3 x the rig's radius (4), and the report lists them
    let text = cnerf(&["floaters", d.path().join("auto").to_str().unwrap(), "--geometry", scene.to_str().unwrap(), "--views", "2"]);
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(d.path().join("auto/floaters/floaters.json")).unwrap()).unwrap();
    // figures when some pixel sees only the environment, else a plain statement (never NaN)
    if report["environment_rays"].as_u64().unwrap() > 0 {
        assert!(text.contains("environment-only rays") && text.contains("near (within"), "{text}");
    } else {
        assert!(text.contains("no environment-only rays seen from") && report["near"].is_null(), "{text}\n{report}");
    }
    assert!(!text.contains("NaN"), "{text}");
    assert!((report["train_distance_max"].as_f64().unwrap() - 4.0).abs() < 1e-3, "{report}");
    let views = report["views"].as_array().unwrap();
    assert_eq!(views.len(), 2, "{report}");
    assert!(views.iter().all(|v| (v["camera_distance"].as_f64().unwrap() - 5.2).abs() < 1e-3), "{report}");
    assert!(d.path().join("auto/floaters/r_0_near_opacity.png").exists());
    // an edit reaching into the shell is refused, naming the inner box; nothing is written
    let script = d.path().join("e.ron");
    let out_file = d.path().join("edited.safetensors");
    std::fs::write(
        &script,
        format!(
            "Edit(renderer: {:?}, inputs: {{ \"g\": File({:?}) }}, operations: [Remove(volume: \"g\", region: Box(min: (0.5, -0.5, -0.5), max: (1.6, 0.5, 0.5)))], outputs: [(volume: \"g\", file: {:?})])",
            d.path().join("auto/renderer.safetensors"),
            vol,
            out_file
        ),
    )
    .unwrap();
    let out = Command::cargo_bin("cnerf").unwrap().args(["edit", script.to_str().unwrap()]).assert().failure();
    let err = String::from_utf8_lossy(&out.get_output().stderr).to_string();
    assert!(err.contains("contracted shell") && err.contains("operations[0]"), "{err}");
    assert!(!out_file.exists());
}
