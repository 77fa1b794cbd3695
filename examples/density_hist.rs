//! Density distribution of a volume under its renderer, against the threshold that decides which
//! bricks a sparse file keeps: `cargo run --release --example density_hist VOLUME RENDERER`.
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let r = cnerf::renderer::load_renderer(std::path::Path::new(&a[2])).unwrap();
    let (v, _) = cnerf::volume::load_volume(std::path::Path::new(&a[1])).unwrap();
    let w = cnerf::renderer::mlp::Weights::new(&r);
    let mut d = cnerf::render::prune::vertex_densities(&v, &w);
    let th = cnerf::render::prune::prune_threshold(v.voxel_size());
    let above = d.iter().filter(|&&x| x > th).count();
    d.sort_by(f32::total_cmp);
    let q = |p: f64| d[((d.len() - 1) as f64 * p) as usize];
    println!("threshold {th:.4}; above {:.1}%; quantiles 10% {:.2e} 50% {:.2e} 90% {:.2e} 99% {:.2e}", above as f64 / d.len() as f64 * 100.0, q(0.1), q(0.5), q(0.9), q(0.99));
}
