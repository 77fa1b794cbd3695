//! `cnerf bench`: speed probe, FMA peak, MLP GFLOP/s, training samples/s and render ms per frame.

use crate::backend::{Backend, BackendChoice};
use crate::dataset::{load, LoadOptions};
use crate::metrics::speed::{backward_kernels, fma_peak, gemm_vs_hand, mlp_throughput, speed_probe};
use crate::render::load::render_occupancy;
use crate::render::RenderOptions;
use crate::renderer::mlp::Weights;
use crate::renderer::GradMode;
use crate::train::trainer::train_on;
use crate::train::{Budget, RendererSource, TrainConfig, TrainJob};
use clap::Args;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Dataset to train on for the throughput figures. Default: `../shared/data/spheres` where it
    /// exists, else the built-in tabletop scene synthesized at 200 × 200 (60 train / 5 test views)
    /// into a temporary directory, so the bench runs anywhere.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Training seconds for the throughput measurement (coarse to fine to 128^3).
    #[arg(long, default_value_t = 20.0)]
    pub seconds: f64,
    /// Frames to time for rendering (200x200 test views).
    #[arg(long, default_value_t = 5)]
    pub frames: usize,
    /// Backends to measure, one after the other in this run (repeat the flag: `--backend cpu
    /// --backend wgpu`); a summary table closes the output.
    #[arg(long, value_enum, default_values_t = [BackendChoice::Cpu])]
    pub backend: Vec<BackendChoice>,
    /// Instead: rendered colour error against the exact volume-rendering integral as the step
    /// shrinks (steps per ray -> error, ms), on an analytic scene.
    #[arg(long)]
    pub convergence: bool,
}

/// The tabletop scene, built into the binary for [`bench_data`].
const BUILT_IN_SCENE: &str = include_str!("../../scenes/tabletop.ron");

/// The bench's dataset: `data`, else `../shared/data/spheres` when present, else the built-in
/// scene synthesized into a temporary directory (returned, so it lives as long as the bench).
fn bench_data(data: Option<&std::path::Path>) -> anyhow::Result<(PathBuf, Option<tempfile::TempDir>)> {
    if let Some(d) = data {
        return Ok((d.to_path_buf(), None));
    }
    let shared = PathBuf::from("../shared/data/spheres");
    if shared.join("transforms_train.json").is_file() {
        return Ok((shared, None));
    }
    let dir = tempfile::tempdir()?;
    let scene = crate::scene::load_scene_str(BUILT_IN_SCENE, std::path::Path::new("built-in:scenes/tabletop.ron"))?;
    let rig = crate::scene::RigDesc { width: 200, height: 200, train: 60, val: 1, test: 5, spp: 1, ..scene.rig };
    let t = Instant::now();
    crate::scene::synth::synthesize(&scene, &rig, dir.path())?;
    println!("no --data and no ../shared/data/spheres: synthesized the built-in tabletop scene (200 x 200, 60 train views) in {:.1} s", t.elapsed().as_secs_f64());
    Ok((dir.path().to_path_buf(), Some(dir)))
}

/// `--convergence`: the table of `render::analytic::convergence`.
fn convergence_table() -> anyhow::Result<()> {
    let rays = 256;
    println!("rendering error against the exact integral ({rays} oblique rays through a 33^3 analytic volume, one thread, best of 3)");
    println!("{:>14} {:>16} {:>15} {:>12}", "steps per ray", "mean |error|", "max |error|", "ms");
    let steps = [1usize, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024, 4096, 16384];
    for r in crate::render::analytic::convergence(&steps, rays) {
        println!("{:>14} {:>16.3e} {:>15.3e} {:>12.3}", r.steps_per_ray, r.mean_abs_error, r.max_abs_error, r.ms);
    }
    Ok(())
}

pub fn run(a: &BenchArgs) -> anyhow::Result<()> {
    if a.convergence {
        return convergence_table();
    }
    println!("threads: {}", rayon::current_num_threads());
    println!("speed probe (start): {:.1} GFLOP/s single thread", speed_probe());
    let (peak_before, isa) = fma_peak();
    let (sps, gf) = mlp_throughput(GradMode::Accumulate, 2.0);
    // the peak measured on both sides of the MLP, the better one: a shared machine that slows
    // down during one probe would otherwise put the MLP above 100 % of it
    let peak = peak_before.max(fma_peak().0);
    println!("FMA peak (measured, all threads, {}, best before and after the MLP): {peak:.1} GFLOP/s", isa.name());
    println!("MLP forward+backward: {:.2} M samples/s, {gf:.1} GFLOP/s ({:.0}% of peak)", sps / 1e6, 100.0 * gf / peak);
    let (sps_f, gf_f) = mlp_throughput(GradMode::Skip, 2.0);
    println!("MLP forward+backward, frozen weights (GradMode::Skip): {:.2} M samples/s, {gf_f:.1} GFLOP/s", sps_f / 1e6);
    for n in [128, 4096] {
        for (shape, hand, crate_gemm) in gemm_vs_hand(n, 5) {
            println!("layer {shape:>12} single thread: hand kernels {hand:6.1} GFLOP/s, gemm crate {crate_gemm:6.1} GFLOP/s ({:.2}x)", hand / crate_gemm);
        }
    }
    for (name, gf) in backward_kernels(1024, 3) {
        println!("backward {name:<34} single thread, 1024 rows: {gf:6.1} GFLOP/s");
    }
    let (data, _built_in) = bench_data(a.data.as_deref())?;
    println!("data: {}", data.display());
    let ds = load(&data, &LoadOptions::default())?;
    let mut rows = vec![];
    // every backend renders the volume the first one trained (same work per frame)
    let mut first_run: Option<tempfile::TempDir> = None;
    for choice in &a.backend {
        let backend = Backend::select(*choice)?;
        println!("== backend {}", backend.describe());
        if let Backend::Wgpu(ctx) = &backend {
            let t = Instant::now();
            ctx.precompile();
            println!("shader compilation: {:.1} s (not in the timings below)", t.elapsed().as_secs_f64());
        }
        let (sps, dir) = bench_training(a, &backend, &ds)?;
        let run = first_run.get_or_insert(dir);
        let ms = bench_render(a, &backend, &ds, run.path())?;
        rows.push((backend.describe(), (sps, ms)));
    }
    if rows.len() > 1 {
        println!("summary (same run, one after the other):");
        for (name, (sps, ms)) in &rows {
            println!("  {name:<70} training {:7.3} M samples/s   render {ms:8.1} ms/frame", sps / 1e6);
        }
    }
    println!("speed probe (end): {:.1} GFLOP/s single thread", speed_probe());
    Ok(())
}

/// Training throughput on one backend: live samples/s, and the run's directory.
fn bench_training(a: &BenchArgs, backend: &Backend, ds: &crate::dataset::Dataset) -> anyhow::Result<(f64, tempfile::TempDir)> {
    let out = tempfile::tempdir()?;
    let mut cfg = TrainConfig::default();
    cfg.eval_at_seconds.clear();
    cfg.eval_every_seconds = 1e9;
    cfg.checkpoint_every_seconds = 0.0;
    let s = train_on(TrainJob { scenes: vec![("bench".into(), ds.clone())], config: cfg.clone(), budget: Budget::Seconds(a.seconds), renderer: RendererSource::New, out: out.path().to_path_buf(), resume: false, progress: false, init_volumes: vec![] }, backend)?;
    println!(
        "training: {:.2} M samples/s (forward + backward, live samples), {:.2} M marched samples/s, {:.1} steps/s, {:.0} rays/s over {:.1} s",
        s.samples_per_second / 1e6,
        s.marched_samples as f64 / s.train_seconds / 1e6,
        s.steps as f64 / s.train_seconds,
        s.rays as f64 / s.train_seconds,
        s.train_seconds
    );
    println!("  stage  steps  seconds  M samples/s  samples/ray  rows/step  ms per step: rays (march+MLP)  scatter  adam  occupancy  renderer");
    for g in &s.stages {
        let n = g.steps.max(1) as f64;
        let ms = |x: f64| 1e3 * x / n;
        println!(
            "  {:>4}^3 {:6} {:8.1} {:12.2} {:12.1} {:10.0} {:29.2} {:8.2} {:5.2} {:10.2} {:9.2}",
            g.resolution,
            g.steps,
            g.seconds,
            g.samples_per_second / 1e6,
            g.live_samples as f64 / (n * s.rays as f64 / s.steps.max(1) as f64),
            g.touched_rows as f64 / n,
            ms(g.step_phases.rays),
            ms(g.step_phases.scatter),
            ms(g.step_phases.adam),
            ms(g.occupancy_seconds),
            ms(g.renderer_update_seconds)
        );
    }
    Ok((s.samples_per_second, out))
}

/// Render ms per frame of a run's volume on one backend.
fn bench_render(a: &BenchArgs, backend: &Backend, ds: &crate::dataset::Dataset, run: &std::path::Path) -> anyhow::Result<f64> {
    // rendering at the final resolution
    let r = crate::renderer::load_renderer(&run.join("renderer.safetensors"))?;
    let (vol, _) = crate::volume::load_volume(&run.join("volumes/bench.safetensors"))?;
    let w = Weights::new(&r);
    let occ = render_occupancy(&vol.view(), &w);
    let opts = RenderOptions::default();
    let frames: Vec<_> = ds.test.iter().take(a.frames.max(1)).collect();
    let scene = backend.scene(&r, &w, vol.view(), &occ)?;
    let _ = scene.render(&frames[0].camera, &opts)?; // warm-up (and shader compilation)
    let t = Instant::now();
    let mut samples = 0;
    for f in &frames {
        samples += scene.render(&f.camera, &opts)?.samples;
    }
    let ms = t.elapsed().as_secs_f64() * 1e3 / frames.len() as f64;
    let k = frames[0].camera.intrinsics;
    println!("render: {ms:.1} ms per {}x{} frame at {}^3 ({:.0} live samples per frame, occupancy {:.1}%)", k.width, k.height, vol.res, samples as f64 / frames.len() as f64, occ.fraction() * 100.0);
    Ok(ms)
}
