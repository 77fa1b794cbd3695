//! Render-time report for every scene at its default rig (run in release:
//! `cargo test --release --test scene_timing -- --ignored --nocapture`).

use cnerf::scene::{load_scene, Split, Tracer};
use std::path::Path;
use std::time::Instant;

#[test]
#[ignore = "timing report, run in release"]
fn default_frame_render_times() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let mut files: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    for f in files {
        let s = load_scene(&f).unwrap();
        let k = s.rig.samples_per_axis().unwrap();
        let cams = s.rig.cameras(Split::Train);
        let tracer = Tracer::new(&s);
        let start = Instant::now();
        let mut worst = 0f64;
        for c in &cams {
            let t = Instant::now();
            std::hint::black_box(tracer.render(c, k));
            worst = worst.max(t.elapsed().as_secs_f64());
        }
        let mean = start.elapsed().as_secs_f64() / cams.len() as f64;
        println!("{:>20}: {}x{} {} spp, mean {:.1} ms / frame, worst {:.1} ms", s.name, s.rig.width, s.rig.height, s.rig.spp, mean * 1e3, worst * 1e3);
    }
}
