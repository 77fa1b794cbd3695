//! `cnerf clean`: a floater injected into a trained volume (an opaque blob in empty space, in view
//! of the training cameras) is found unneeded and emptied, while the object the photos show stays:
//! the cleaned volume scores within a bound of the volume before the injection, the injected one
//! clearly below it.

mod common;

use assert_cmd::Command;
use common::{eval_psnr, run_ok as run};
use std::path::Path;

fn cnerf() -> Command {
    Command::new(common::cnerf_bin())
}

/// `cnerf synth` of the toy into `dir/toy` at `size`² pixels (1 validation view).
fn toy_dataset(dir: &Path, size: usize, train: usize, test: usize) -> std::path::PathBuf {
    let data = dir.join("toy");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/toy.ron");
    let (size, train, test) = (size.to_string(), train.to_string(), test.to_string());
    run(&["synth", scene.to_str().unwrap(), "--out", data.to_str().unwrap(), "--width", &size, "--height", &size, "--train", &train, "--val", "1", "--test", &test]);
    data
}

#[test]
fn clean_empties_an_injected_floater_and_keeps_the_object() {
    let t = tempfile::tempdir().unwrap();
    let data = toy_dataset(t.path(), 48, 40, 4);
    let cfg = t.path().join("c.ron");
    std::fs::write(&cfg, "(stages: [(resolution: 16, until: Share(0.2)), (resolution: 32, until: Share(0.3)), (resolution: 64, until: Share(0.5))], rays_per_batch: 1024, eval_views: 2, eval_every_seconds: 1000.0, seed: 5)").unwrap();
    let out = t.path().join("run");
    run(&["train", data.to_str().unwrap(), "--out", out.to_str().unwrap(), "--steps", "500", "--config", cfg.to_str().unwrap()]);
    let renderer = out.join("renderer.safetensors");
    let vol = out.join("volumes/toy.safetensors");
    let score = |f: &Path| eval_psnr(&run(&["eval", f.to_str().unwrap(), "--renderer", renderer.to_str().unwrap(), "--data", data.to_str().unwrap(), "--out", t.path().join("ev").to_str().unwrap()]));
    let before = score(&vol);

    // an opaque blob of 4^3 vertices in the empty corner (0.3, -0.3, 0.3) of the toy's box: the
    // feature of the densest vertex of the trained volume
    let (mut v, meta) = cnerf::volume::load_volume(&vol).unwrap();
    let (r, ch) = (v.res, v.channels);
    let view = v.view();
    let vertex = |p: glam::Vec3| view.grid_from_world(p).round().as_uvec3();
    let at = |x: u32, y: u32, z: u32| cnerf::volume::vertex_index(r, ch, x as usize, y as usize, z as usize, 0);
    let weights = cnerf::renderer::mlp::Weights::new(&cnerf::renderer::load_renderer(&renderer).unwrap());
    let feats: Vec<[f32; cnerf::renderer::FEATURES]> = v.data.chunks_exact(ch).map(|f| f.try_into().unwrap()).collect();
    let sigma = cnerf::renderer::mlp::densities(&weights, &feats);
    let densest = (0..sigma.len()).max_by(|&a, &b| sigma[a].total_cmp(&sigma[b])).unwrap();
    let feature: Vec<f32> = feats[densest].to_vec();
    let c = vertex(glam::Vec3::new(0.3, -0.3, 0.3));
    for z in c.z - 2..c.z + 2 {
        for y in c.y - 2..c.y + 2 {
            for x in c.x - 2..c.x + 2 {
                let i = at(x, y, z);
                v.data[i..i + ch].copy_from_slice(&feature);
            }
        }
    }
    let injected = t.path().join("injected.safetensors");
    cnerf::volume::save_volume(&injected, &v, &meta).unwrap();
    let with_blob = score(&injected);
    assert!(with_blob < before - 0.5, "the blob should show: {before:.2} -> {with_blob:.2} dB");

    let cleaned = t.path().join("cleaned.safetensors");
    let text = run(&["clean", injected.to_str().unwrap(), "--renderer", renderer.to_str().unwrap(), "--data", data.to_str().unwrap(), "--out", cleaned.to_str().unwrap()]);
    assert!(text.contains("pass 1:") && text.contains("unneeded") && text.contains("predicted"), "{text}");
    let after = score(&cleaned);
    eprintln!("toy test views: before {before:.2}, with the blob {with_blob:.2}, cleaned {after:.2} dB\n{text}");
    assert!(after > before - 0.3, "cleaning should take the blob out and keep the toy: before {before:.2}, with the blob {with_blob:.2}, cleaned {after:.2} dB\n{text}");
    // the blob's vertices now hold the empty feature
    let (cv, _) = cnerf::volume::load_volume(&cleaned).unwrap();
    let i = at(c.x, c.y, c.z);
    assert_ne!(&cv.data[i..i + ch], feature.as_slice(), "the blob's centre vertex was emptied");

    // the input is never overwritten
    let e = cnerf().args(["clean", injected.to_str().unwrap(), "--renderer", renderer.to_str().unwrap(), "--data", data.to_str().unwrap(), "--out", injected.to_str().unwrap()]).assert().failure();
    assert!(String::from_utf8_lossy(&e.get_output().stderr).contains("is the input"));
}

#[test]
fn clean_at_stages_runs_between_stages_and_training_still_clears_a_floor() {
    let t = tempfile::tempdir().unwrap();
    let data = toy_dataset(t.path(), 40, 30, 3);
    let cfg = t.path().join("c.ron");
    std::fs::write(&cfg, "(clean_at_stages: 2, stages: [(resolution: 16, until: Share(0.3)), (resolution: 32, until: Share(0.7))], rays_per_batch: 1024, eval_views: 2, eval_every_seconds: 1000.0, seed: 2)").unwrap();
    let out = t.path().join("run");
    let o = cnerf().args(["train", data.to_str().unwrap(), "--out", out.to_str().unwrap(), "--steps", "300", "--config", cfg.to_str().unwrap()]).assert().success();
    let err = String::from_utf8_lossy(&o.get_output().stderr).to_string();
    assert!(err.contains("cleaned at 16^3"), "one cleaning, before the 32^3 stage: {err}");
    let psnr = eval_psnr(&run(&["eval", out.to_str().unwrap()]));
    assert!(psnr > 22.0, "toy with cleaning between stages: {psnr:.2} dB");
}
