use cnerf::renderer::{mlp::Weights, GradMode, MlpBatch, Renderer, RendererSpec};
use std::time::Instant;
fn main() {
    let r: Renderer<f32> = Renderer::init(RendererSpec::default(), 1);
    let w = Weights::new(&r);
    let n = 256;
    let mut m = MlpBatch::default();
    m.feat = (0..n).map(|i| std::array::from_fn(|c| ((i * 16 + c) as f32 * 0.37).sin())).collect();
    m.sh = vec![cnerf::math::sh::sh_encode([0.0f32, 0.6, 0.8]); 8];
    m.ray_bias = m.sh.iter().map(|s| w.ray_bias(s)).collect();
    m.ray_of = (0..n as u32).map(|i| i % 8).collect();
    let ds = vec![0.1f32; n];
    let dr = vec![[0.1f32; 3]; n];
    let mut g = vec![0.0; r.params.len()];
    for mode in [GradMode::Accumulate, GradMode::Skip] {
    let t = Instant::now();
    let iters = 4000;
    for _ in 0..iters {
        m.density_forward(&w);
        m.color_forward(&w);
        m.backward(&w, &ds, &dr, &mut g, mode);
    }
    let s = t.elapsed().as_secs_f64();
    let samples = (iters * n) as f64;
    println!("{mode:?}: {:.2} M samples/s single thread, {:.1} GFLOP/s", samples / s / 1e6, samples * 3.0 * 2.0 * 3264.0 / s / 1e9);
    }
    let t = Instant::now();
    for _ in 0..4000 { m.density_forward(&w); }
    println!("density fwd only {:.2} M/s", 4000.0*n as f64/t.elapsed().as_secs_f64()/1e6);
}
