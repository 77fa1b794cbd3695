//! Dev probe: the renderer MLP's forward + backward (`MlpBatch`) on one thread, ns per sample,
//! for profiling the work around the dense kernels.
use cnerf::metrics::speed::{mlp_throughput, synthetic_batch};
use cnerf::renderer::mlp::Weights;
use cnerf::renderer::{GradMode, Renderer, RendererSpec};
use std::time::Instant;

fn main() {
    let seconds: f64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(3.0);
    let r: Renderer<f32> = Renderer::init(RendererSpec::default(), 1);
    let w = Weights::new(&r);
    let n = 1024;
    let mut m = synthetic_batch(&w, n, 8);
    let ds = vec![0.1f32; n];
    let dr = vec![[0.1f32; 3]; n];
    let mut g = vec![0.0; r.params.len()];
    // the whole forward + backward as `cnerf bench` times it (batches of 256), on one thread
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("thread pool");
    for mode in [GradMode::Accumulate, GradMode::Skip] {
        let (sps, _) = one.install(|| mlp_throughput(mode, seconds));
        println!("{mode:?}: {:.1} ns/sample", 1e9 / sps);
    }
    let time = |label: &str, f: &mut dyn FnMut()| {
        let t = Instant::now();
        let mut reps = 0usize;
        while t.elapsed().as_secs_f64() < seconds / 3.0 {
            f();
            reps += 1;
        }
        println!("{label:<24} {:6.1} ns/sample", t.elapsed().as_secs_f64() * 1e9 / (reps * n) as f64);
    };
    time("density_forward", &mut || m.density_forward(&w));
    time("color_forward", &mut || m.color_forward(&w));
    time("backward (accumulate)", &mut || m.backward(&w, &ds, &dr, &mut g, GradMode::Accumulate));
    time("backward (skip)", &mut || m.backward(&w, &ds, &dr, &mut g, GradMode::Skip));
    std::hint::black_box(&g);
}
