//! Dev probe: the renderer MLP's forward + backward (`MlpBatch`) on one thread, ns per sample,
//! for profiling the work around the dense kernels.
use cnerf::math::sh::sh_encode;
use cnerf::renderer::mlp::{MlpBatch, Weights};
use cnerf::renderer::{GradMode, Renderer, RendererSpec};
use std::time::Instant;

fn main() {
    let seconds: f64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(3.0);
    let r: Renderer<f32> = Renderer::init(RendererSpec::default(), 1);
    let w = Weights::new(&r);
    let n = 1024;
    let mut m = MlpBatch::default();
    m.feat = (0..n).map(|i| std::array::from_fn(|c| ((i * 16 + c) as f32 * 0.37).sin())).collect();
    m.sh = (0..128).map(|i| sh_encode([0.0f32, (i as f32).sin(), (i as f32).cos()])).collect();
    m.ray_bias = m.sh.iter().map(|s| w.ray_bias(s)).collect();
    m.ray_of = (0..n as u32).map(|i| i / 8).collect();
    let ds = vec![0.1f32; n];
    let dr = vec![[0.1f32; 3]; n];
    let mut g = vec![0.0; r.params.len()];
    for mode in [GradMode::Accumulate, GradMode::Skip] {
        let t = Instant::now();
        let mut done = 0usize;
        while t.elapsed().as_secs_f64() < seconds {
            for _ in 0..16 {
                m.density_forward(&w);
                m.color_forward(&w);
                m.backward(&w, &ds, &dr, &mut g, mode);
                done += n;
            }
        }
        println!("{mode:?}: {:.1} ns/sample", t.elapsed().as_secs_f64() * 1e9 / done as f64);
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
