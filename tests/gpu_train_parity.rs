//! The wgpu training kernels against the CPU reference (`render::pipeline::ChunkWork` forward and
//! backward, `volume::scatter_add`, `train::adam`, `volume::resample`), seeded random inputs at two
//! sizes (below and well above a workgroup of 64), edge cases (rays that miss, opaque samples, Huber
//! loss, frozen renderer), both scatter paths (native float atomics and the CAS loop).
//!
//! Tolerances: per-ray colour / opacity / loss within 2e-5 absolute; gradients (renderer and
//! volume) within 2e-4 of the largest CPU gradient entry plus 1e-4 relative per entry (sums run in
//! a different order: tiles and atomics on the device, z-slabs and tasks on the CPU).

use cnerf::backend::wgpu::layout::GpuRay;
use cnerf::backend::wgpu::render::gpu_ray;
use cnerf::backend::wgpu::train::GpuTrainer;
use cnerf::backend::wgpu::{test_context, test_context_cas, GpuContext};
use cnerf::camera::Ray;
use cnerf::dataset::Aabb;
use cnerf::math::blend::AlphaBlend;
use cnerf::render::load::render_occupancy;
use cnerf::render::march::Marcher;
use cnerf::render::pipeline::ChunkWork;
use cnerf::renderer::mlp::Weights;
use cnerf::renderer::{GradMode, Layout, Renderer, RendererSpec, FEATURES};
use cnerf::train::adam::{update_rows_compact, AdamParams, AdamState, RowMoments};
use cnerf::train::config::Loss;
use cnerf::train::step::{ray_loss, ray_loss_corrected};
use cnerf::volume::{scatter_add, DenseVolume, Occupancy};
use glam::Vec3;
use rand::{Rng, SeedableRng};
use std::sync::Arc;

fn scene(res: usize, seed: u64, density_bias: f32) -> (Renderer, DenseVolume, Occupancy) {
    scene_spec(res, seed, density_bias, RendererSpec::default())
}

fn scene_spec(res: usize, seed: u64, density_bias: f32, spec: RendererSpec) -> (Renderer, DenseVolume, Occupancy) {
    let b = Aabb::new(Vec3::new(-1.0, -0.8, -0.6), Vec3::new(1.0, 0.9, 0.7));
    let mut v = DenseVolume::random(res, FEATURES, b, 1.0, seed);
    for z in 0..res {
        for y in 0..res {
            for x in 0..res {
                v.data[cnerf::volume::vertex_index(res, FEATURES, x, y, z, 0)] += 3.0 * (x as f32 / (res - 1) as f32 - 0.5);
            }
        }
    }
    let mut r: Renderer = Renderer::init(spec, seed + 7);
    r.params[Layout::new().b2.start] = density_bias;
    let occ = render_occupancy(&v.view(), &Weights::new(&r));
    (r, v, occ)
}

/// Rays, jitters, backgrounds, targets.
type RaySet = (Vec<Ray>, Vec<f32>, Vec<[f32; 3]>, Vec<[f32; 3]>);

/// Seeded rays from a sphere of radius 3 towards jittered points near the box; every 7th misses.
fn rays(n: usize, seed: u64) -> RaySet {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let mut out = (vec![], vec![], vec![], vec![]);
    for i in 0..n {
        let o = Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)).normalize() * 3.0;
        let aim = if i % 7 == 3 { o * 2.0 } else { Vec3::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5), rng.random_range(-0.4..0.4)) };
        out.0.push(Ray { origin: o, dir: (aim - o).normalize(), z_per_t: 1.0 });
        out.1.push(rng.random::<f32>());
        out.2.push([rng.random::<f32>(), rng.random::<f32>(), rng.random::<f32>()]);
        out.3.push([rng.random::<f32>(), rng.random::<f32>(), rng.random::<f32>()]);
    }
    out
}

fn close_rel(name: &str, cpu: &[f32], gpu: &[f32]) {
    assert_eq!(cpu.len(), gpu.len(), "{name}: lengths");
    let scale = cpu.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let mut worst = 0.0f32;
    for (i, (a, b)) in cpu.iter().zip(gpu).enumerate() {
        let d = (a - b).abs();
        assert!(d <= 2e-4 * scale + 1e-4 * a.abs(), "{name}[{i}]: cpu {a} gpu {b} (scale {scale})");
        worst = worst.max(d / scale.max(1e-30));
    }
    println!("{name}: {} values, max |d| / max |cpu| = {worst:.2e}", cpu.len());
}

fn pass(ctx: Arc<GpuContext>, name: &str, res: usize, n_rays: usize, density_bias: f32, loss: Loss, frozen: bool) {
    pass_chunked(ctx, name, res, n_rays, density_bias, loss, AlphaBlend::Srgb, frozen, usize::MAX, RendererSpec::default())
}

#[allow(clippy::too_many_arguments)]
fn pass_chunked(ctx: Arc<GpuContext>, name: &str, res: usize, n_rays: usize, density_bias: f32, loss: Loss, blend: AlphaBlend, frozen: bool, chunk: usize, spec: RendererSpec) {
    pass_in(ctx, name, res, n_rays, density_bias, loss, blend, frozen, chunk, spec, None, 0.0, 0.0)
}

/// [`pass_chunked`], the volume contracted (shell thickness 1, its grid box the outer box) with
/// the shell penalty `Some(shell_opacity)`, and the distortion loss of weight `distortion`.
#[allow(clippy::too_many_arguments)]
fn pass_in(ctx: Arc<GpuContext>, name: &str, res: usize, n_rays: usize, density_bias: f32, loss: Loss, blend: AlphaBlend, frozen: bool, chunk: usize, spec: RendererSpec, contracted: Option<f32>, distortion: f32, opacity_weight: f32) {
    pass_gated(ctx, name, res, n_rays, density_bias, loss, blend, frozen, chunk, spec, contracted, distortion, opacity_weight, SkyGate::default())
}

/// The shell penalty's sky gate (power, floor) and the distortion loss's sky sample (`ChunkWork`).
#[derive(Clone, Copy, Default)]
struct SkyGate {
    power: f32,
    floor: f32,
    distortion_sky: bool,
}

/// [`pass_in`] with the sky options.
#[allow(clippy::too_many_arguments)]
fn pass_gated(ctx: Arc<GpuContext>, name: &str, res: usize, n_rays: usize, density_bias: f32, loss: Loss, blend: AlphaBlend, frozen: bool, chunk: usize, spec: RendererSpec, contracted: Option<f32>, distortion: f32, opacity_weight: f32, gate: SkyGate) {
    let (r, mut v, mut occ) = scene_spec(res, n_rays as u64 + res as u64, density_bias, spec);
    if contracted.is_some() {
        v.space = cnerf::volume::VolumeSpace::Contracted { shell: 1.0 };
        occ = render_occupancy(&v.view(), &Weights::new(&r));
    }
    let (rs, jit, bgs, tgs) = rays(n_rays, 11 + n_rays as u64);
    // CPU reference
    let w = Weights::new(&r);
    let marcher = Marcher::new(v.scene_box, v.res, 0.5, &occ, 4096).in_space(v.space);
    let mut c = ChunkWork::<f32>::default();
    for i in 0..n_rays {
        c.push_ray(rs[i], jit[i], [0.0; 3]);
    }
    c.forward(&w, &v.view(), &marcher);
    let (mut d_rgb, mut d_tn) = (vec![], vec![]);
    let mut losses = vec![];
    // each ray's ground-truth alpha, the opacity term's target (TrainBackground::Expected)
    let alpha_gt = |i: usize| (i % 5) as f32 / 4.0;
    for (i, ((o, t), bg)) in c.outputs.iter().zip(&tgs).zip(&bgs).enumerate() {
        let rl = ray_loss(loss, blend, o, *bg, *t).with_opacity_term(opacity_weight, o.opacity, alpha_gt(i));
        losses.push((rl.loss, rl.se));
        let s = 1.0 / n_rays as f32;
        d_rgb.push(rl.d_rgb.map(|v| v * s));
        d_tn.push(rl.d_tn * s);
    }
    c.shell_penalty = contracted.map_or(0.0, |l| l * (1.0 / n_rays as f32));
    (c.shell_sky_power, c.shell_sky_floor) = (gate.power, gate.floor);
    c.distortion = (distortion > 0.0).then(|| {
        let grid_span = (marcher.grid_per_world * marcher.scene_box.size()).max_element();
        cnerf::render::pipeline::DistortionLoss { weight: distortion * (1.0 / n_rays as f32), s_per_grid: 1.0 / grid_span, ds: 0.5 / grid_span, sky: gate.distortion_sky }
    });
    if contracted.is_some() {
        let shell = c.points.iter().filter(|p| p.shell).count();
        let sky = c.points.iter().filter(|p| p.sky).count();
        assert!(shell > 10 && sky > 0, "{name}: the rays should sample the shell ({shell}) and the sky ({sky})");
    }
    let mut rgrad = vec![0.0f32; r.params.len()];
    c.backward(&w, &d_rgb, &d_tn, &mut rgrad, if frozen { GradMode::Skip } else { GradMode::Overwrite });
    let mut vgrad = vec![0.0f32; v.data.len()];
    let mut touched = vec![0u32; v.vertex_count()];
    for (p, d) in c.points.iter().zip(&c.mlp.dfeat) {
        scatter_add(&mut vgrad, res, FEATURES, p.p_grid, d);
        let (b, _) = cnerf::math::trilinear::trilinear_cell(p.p_grid, res);
        for k in 0..8 {
            let o = cnerf::math::trilinear::corner_offset(k);
            touched[((b[2] + o[2]) * res + b[1] + o[1]) * res + b[0] + o[0]] = 1;
        }
    }
    // device
    let mut g = GpuTrainer::new(ctx, &r, &[], &[], &[(&v, &[], &[], &occ)]).expect("upload");
    g.chunk_rays = chunk;
    g.shell_opacity = contracted.unwrap_or(0.0);
    g.distortion = distortion;
    g.opacity_weight = opacity_weight;
    (g.shell_sky_power, g.shell_sky_floor, g.distortion_sky) = (gate.power, gate.floor, gate.distortion_sky);
    let gr: Vec<GpuRay> = (0..n_rays).map(|i| gpu_ray(&rs[i], jit[i], bgs[i])).collect();
    let tg: Vec<[f32; 4]> = tgs.iter().enumerate().map(|(i, t)| [t[0], t[1], t[2], alpha_gt(i)]).collect();
    let out = g.forward_backward(0, &gr, &tg, if loss == Loss::Huber { 1 } else { 0 }, blend, 0.5, 4096, frozen).expect("pass");
    assert_eq!(out.samples, c.live_count(), "{name}: live samples");
    let mut worst = 0.0f32;
    for (i, o) in c.outputs.iter().enumerate() {
        let (a, b) = (out.ray_out[2 * i], out.ray_out[2 * i + 1]);
        for (x, y) in [(a[0], o.rgb[0]), (a[1], o.rgb[1]), (a[2], o.rgb[2]), (a[3], o.opacity), (b[0], losses[i].0), (b[1], losses[i].1), (b[2], o.depth)] {
            worst = worst.max((x - y).abs());
        }
    }
    println!("{name}: {n_rays} rays, {} samples, max |d| per-ray outputs {worst:.2e}", out.samples);
    assert!(worst <= 2e-5, "{name}: per-ray outputs differ by {worst}");
    let gg = g.read_renderer_grad().expect("read");
    if frozen {
        assert!(gg.iter().all(|&x| x == 0.0), "{name}: frozen pass wrote renderer gradients");
    } else {
        close_rel(&format!("{name} renderer grad"), &rgrad, &gg);
    }
    let (gv, gt) = g.read_scene_grad(0).expect("read");
    close_rel(&format!("{name} volume grad"), &vgrad, &gv);
    assert_eq!(gt, touched, "{name}: touched vertices");
}

#[test]
fn forward_backward_matches_cpu_two_sizes() {
    let Some(ctx) = test_context("forward_backward two sizes") else { return };
    pass(ctx.clone(), "20 rays at 9^3", 9, 20, -1.0, Loss::Mse, false);
    pass(ctx, "400 rays at 17^3", 17, 400, 0.0, Loss::Mse, false);
}

#[test]
fn forward_backward_edge_cases() {
    let Some(ctx) = test_context("forward_backward edge cases") else { return };
    // opaque: the first samples terminate the rays
    pass(ctx.clone(), "opaque, Huber", 9, 70, 12.0, Loss::Huber, false);
    // thin medium: samples all the way through, small gradients
    pass(ctx.clone(), "thin (low density)", 9, 30, -4.0, Loss::Mse, false);
    // frozen renderer: no weight gradients
    pass(ctx.clone(), "frozen", 9, 30, -1.0, Loss::Mse, true);
    // the linear-light blend (the loss through its other branch)
    pass_chunked(ctx.clone(), "linear blend", 9, 40, -1.0, Loss::Mse, AlphaBlend::Linear, false, usize::MAX, RendererSpec::default());
    pass_chunked(ctx.clone(), "linear blend, Huber, semi-transparent", 9, 40, -2.5, Loss::Huber, AlphaBlend::Linear, false, usize::MAX, RendererSpec::default());
    // every ray misses: no samples at all
    let (r, v, occ) = scene(5, 1, -1.0);
    let mut g = GpuTrainer::new(ctx, &r, &[], &[], &[(&v, &[], &[], &occ)]).expect("upload");
    let ray = gpu_ray(&Ray { origin: Vec3::new(5.0, 5.0, 5.0), dir: Vec3::X, z_per_t: 1.0 }, 0.5, [0.25, 0.5, 1.0]);
    let out = g.forward_backward(0, &[ray; 3], &[[0.0; 4]; 3], 0, AlphaBlend::Srgb, 0.5, 4096, false).expect("pass");
    assert_eq!(out.samples, 0);
    // nothing composited (the premultiplied colour and opacity are 0); the loss sees the background:
    // (0.25^2 + 0.5^2 + 1) / 3
    assert_eq!(&out.ray_out[0], &[0.0, 0.0, 0.0, 0.0]);
    assert!((out.ray_out[1][0] - (0.0625 + 0.25 + 1.0) / 3.0).abs() < 1e-6, "{:?}", out.ray_out[1]);
    assert!(g.read_renderer_grad().unwrap().iter().all(|&x| x == 0.0));
}

#[test]
fn chunked_pass_matches_cpu() {
    // a batch run as chunks of 50 rays (what happens when its samples exceed one binding)
    let Some(ctx) = test_context("chunked pass") else { return };
    pass_chunked(ctx.clone(), "130 rays in chunks of 50", 9, 130, 0.0, Loss::Mse, AlphaBlend::Srgb, false, 50, RendererSpec::default());
    // and a view-independent renderer (no SH weights, their gradient stays zero)
    pass_chunked(ctx, "view-independent", 9, 90, 0.0, Loss::Mse, AlphaBlend::Srgb, false, usize::MAX, RendererSpec { view_dependent: false });
}

#[test]
fn contracted_pass_matches_cpu() {
    // an unbounded scene's grid: the shell's steps of dt in contracted length, the sky sample's
    // long segment, and the shell penalty's gradient, against the CPU step's pipeline
    let Some(ctx) = test_context("contracted pass") else { return };
    pass_in(ctx.clone(), "contracted, shell penalty 0.05", 9, 120, -1.0, Loss::Mse, AlphaBlend::Srgb, false, usize::MAX, RendererSpec::default(), Some(0.05), 0.0, 0.0);
    pass_in(ctx, "contracted, no penalty, semi-transparent", 9, 60, -3.0, Loss::Mse, AlphaBlend::Srgb, false, usize::MAX, RendererSpec::default(), Some(0.0), 0.0, 0.0);
}

#[test]
fn cas_scatter_matches_cpu() {
    let Some(ctx) = test_context_cas("CAS-loop scatter") else { return };
    assert!(!ctx.float_atomics);
    pass(ctx, "CAS scatter, 150 rays at 9^3", 9, 150, 0.0, Loss::Mse, false);
}

#[test]
fn adam_matches_cpu_dense_and_sparse() {
    let Some(ctx) = test_context("adam") else { return };
    let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
    let res = 5;
    let (r, v, occ) = scene(res, 2, -1.0);
    let n = v.data.len();
    let rnd = |rng: &mut rand_pcg::Pcg64, n: usize, s: f32| -> Vec<f32> { (0..n).map(|_| rng.random_range(-s..s)).collect() };
    let (vm, vv): (Vec<f32>, Vec<f32>) = (rnd(&mut rng, n, 0.1), rnd(&mut rng, n, 0.1).iter().map(|x| x.abs()).collect());
    let (rm, rv): (Vec<f32>, Vec<f32>) = (rnd(&mut rng, r.params.len(), 0.1), rnd(&mut rng, r.params.len(), 0.1).iter().map(|x| x.abs()).collect());
    let g = GpuTrainer::new(ctx.clone(), &r, &rm, &rv, &[(&v, &vm, &vv, &occ)]).expect("upload");
    // gradients: set through a pass would be indirect; write them straight into the buffers
    let rgrad = rnd(&mut rng, r.params.len(), 1.0);
    ctx.write(&g.renderer.grad, &rgrad);
    let mut vgrad = vec![0.0f32; n];
    let mut touched = vec![0u32; v.vertex_count()];
    let rows: Vec<u32> = (0..v.vertex_count() as u32).filter(|i| i % 3 == 1).collect();
    for &row in &rows {
        touched[row as usize] = 1;
        for c in 0..FEATURES {
            vgrad[row as usize * FEATURES + c] = rng.random_range(-1.0..1.0);
        }
    }
    ctx.write(&g.scenes[0].grad, &vgrad);
    ctx.write(&g.scenes[0].touched, &touched);
    g.adam_renderer(0.01, 3);
    g.adam_volume(0, 0.05, 7);
    // CPU
    let hp = AdamParams::default();
    let mut ra = AdamState { m: rm, v: rv, step: 2 };
    let mut rp = r.params.clone();
    ra.update_dense(&hp, 0.01, &mut rp, &rgrad);
    let (mut vp, mut mv) = (v.data.clone(), RowMoments::<FEATURES>::from_split(&vm, &vv, 6));
    let grads: Vec<[f32; FEATURES]> = rows.iter().map(|&r| std::array::from_fn(|c| vgrad[r as usize * FEATURES + c])).collect();
    assert!(!update_rows_compact::<FEATURES>(&hp, 0.05, 7, &rows, &grads, &mut vp, &mut mv.rows), "the reference update stays in range");
    let (m2, v2) = mv.split();
    let (gp, gm, gvv) = g.read_renderer().unwrap();
    for (name, a, b) in [("renderer params", &rp, &gp), ("renderer m", &ra.m, &gm), ("renderer v", &ra.v, &gvv)] {
        let d = a.iter().zip(b.iter()).fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
        assert!(d <= 1e-6, "{name}: {d}");
    }
    let (sp, sm, sv) = g.read_scene(0).unwrap();
    for (name, a, b) in [("volume", &vp, &sp), ("volume m", &m2, &sm), ("volume v", &v2, &sv)] {
        let d = a.iter().zip(b.iter()).fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
        assert!(d <= 1e-6, "{name}: {d}");
    }
    let (gg, gt) = g.read_scene_grad(0).unwrap();
    assert!(gg.iter().all(|&x| x == 0.0) && gt.iter().all(|&t| t == 0), "gradient and marks cleared");
}

#[test]
fn upsample_and_density_match_cpu() {
    let Some(ctx) = test_context("upsample") else { return };
    for (res, new_res) in [(3usize, 5usize), (9, 17)] {
        let (r, v, occ) = scene(res, 4, -1.0);
        let mut g = GpuTrainer::new(ctx.clone(), &r, &[], &[], &[(&v, &v.data, &v.data, &occ)]).expect("upload");
        let up = v.resampled(new_res);
        let occ2 = Occupancy::full(new_res - 1, v.scene_box);
        g.upsample(0, new_res, true, &occ2).unwrap();
        let (gv, gm, _) = g.read_scene(0).unwrap();
        let d = up.data.iter().zip(&gv).fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        let dm = up.data.iter().zip(&gm).fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(d <= 1e-5 && dm <= 1e-5, "{res} -> {new_res}: {d} {dm}");
        // density at points of the upsampled volume
        let pts: Vec<[f32; 3]> = (0..300).map(|i| [(i % 17) as f32 * 0.93, (i % 13) as f32 * 1.21, (i % 11) as f32 * 1.5]).collect();
        let gs = g.density_at(0, &pts).unwrap();
        let mut m = cnerf::renderer::MlpBatch::<f32>::default();
        m.feat = pts.iter().map(|p| up.view().gather_fixed::<FEATURES>(*p)).collect();
        m.density_forward(&Weights::new(&r));
        for (a, b) in m.sigma.iter().zip(&gs) {
            assert!((a - b).abs() <= 1e-5 * a.abs().max(1.0), "sigma {a} vs {b}");
        }
    }
}

#[test]
fn distortion_pass_matches_cpu() {
    // mip-NeRF 360's distortion loss on each ray's weights: a bounded volume, and a contracted one
    // (shell path lengths, the sky sample left out) with the shell penalty beside it
    let Some(ctx) = test_context("distortion pass") else { return };
    pass_in(ctx.clone(), "distortion 0.01, bounded", 9, 120, -1.0, Loss::Mse, AlphaBlend::Srgb, false, usize::MAX, RendererSpec::default(), None, 0.01, 0.0);
    pass_in(ctx.clone(), "distortion 0.01, contracted, shell penalty 0.05", 9, 120, -1.0, Loss::Mse, AlphaBlend::Srgb, false, usize::MAX, RendererSpec::default(), Some(0.05), 0.01, 0.0);
    // the sky sample in the distortion loss's pairs, and the shell penalty gated on the sky
    let gate = SkyGate { power: 8.0, floor: 0.1, distortion_sky: true };
    pass_gated(ctx.clone(), "distortion 0.01 with the sky, contracted, shell penalty 0.05 gated (8, 0.1)", 9, 120, -1.0, Loss::Mse, AlphaBlend::Srgb, false, usize::MAX, RendererSpec::default(), Some(0.05), 0.01, 0.0, gate);
    pass_gated(ctx, "contracted, semi-transparent, shell penalty 0.05 gated (2, 0)", 9, 60, -3.0, Loss::Mse, AlphaBlend::Srgb, false, usize::MAX, RendererSpec::default(), Some(0.05), 0.0, 0.0, SkyGate { power: 2.0, floor: 0.0, distortion_sky: false });
}

#[test]
fn opacity_term_pass_matches_cpu() {
    // TrainBackground::Expected's v (a - a_gt)^2 on each ray's opacity, a_gt in the target's w: on
    // a grey background (its mean), MSE and Huber, with partly transparent rays
    let Some(ctx) = test_context("opacity term pass") else { return };
    pass_in(ctx.clone(), "opacity term 1/12, MSE", 9, 120, -1.0, Loss::Mse, AlphaBlend::Srgb, false, usize::MAX, RendererSpec::default(), None, 0.0, 1.0 / 12.0);
    pass_in(ctx, "opacity term 0.5, Huber, semi-transparent", 9, 60, -3.0, Loss::Huber, AlphaBlend::Srgb, false, usize::MAX, RendererSpec::default(), None, 0.0, 0.5);
}

#[test]
fn colour_corrected_pass_matches_cpu() {
    // each ray's image correction (an exposure and white-balance change, away from the identity)
    // applied to its blended prediction before the loss, and the correction's gradient per ray
    let Some(ctx) = test_context("colour-corrected pass") else { return };
    let (r, v, occ) = scene(9, 31, -1.0);
    let n_rays = 90;
    let (rs, jit, bgs, tgs) = rays(n_rays, 5);
    let corr = |i: usize| -> [f32; 12] {
        let e = 1.0 + 0.15 * ((i % 3) as f32 - 1.0);
        [e * 1.05, 0.02, -0.01, 0.01, e, 0.03, -0.02, 0.0, e * 0.95, 0.01 * (i % 2) as f32, -0.005, 0.0]
    };
    let w = Weights::new(&r);
    let marcher = Marcher::new(v.scene_box, v.res, 0.5, &occ, 4096);
    let mut c = ChunkWork::<f32>::default();
    for i in 0..n_rays {
        c.push_ray(rs[i], jit[i], [0.0; 3]);
    }
    c.forward(&w, &v.view(), &marcher);
    let s = 1.0 / n_rays as f32;
    let (mut d_rgb, mut d_tn, mut cgrad, mut losses) = (vec![], vec![], vec![], vec![]);
    for (i, ((o, t), bg)) in c.outputs.iter().zip(&tgs).zip(&bgs).enumerate() {
        let mut g = [0.0f32; 12];
        let rl = ray_loss_corrected(Loss::Mse, AlphaBlend::Srgb, o, *bg, *t, Some((&corr(i), &mut g)));
        losses.push(rl.loss);
        cgrad.extend(g);
        d_rgb.push(rl.d_rgb.map(|x| x * s));
        d_tn.push(rl.d_tn * s);
    }
    let mut rgrad = vec![0.0f32; r.params.len()];
    c.backward(&w, &d_rgb, &d_tn, &mut rgrad, GradMode::Overwrite);
    let mut vgrad = vec![0.0f32; v.data.len()];
    for (p, d) in c.points.iter().zip(&c.mlp.dfeat) {
        scatter_add(&mut vgrad, v.res, FEATURES, p.p_grid, d);
    }
    let mut g = GpuTrainer::new(ctx, &r, &[], &[], &[(&v, &[], &[], &occ)]).expect("upload");
    let gr: Vec<GpuRay> = (0..n_rays).map(|i| gpu_ray(&rs[i], jit[i], bgs[i])).collect();
    let tg: Vec<[f32; 4]> = tgs.iter().map(|t| [t[0], t[1], t[2], 0.0]).collect();
    let cs: Vec<[f32; 12]> = (0..n_rays).map(corr).collect();
    let out = g.forward_backward_corrected(0, &gr, &tg, Some(&cs), 0, AlphaBlend::Srgb, 0.5, 4096, false).expect("pass");
    assert_eq!(out.samples, c.live_count());
    let worst = losses.iter().enumerate().map(|(i, l)| (out.ray_out[2 * i + 1][0] - l).abs()).fold(0.0f32, f32::max);
    println!("colour-corrected: {n_rays} rays, {} samples, max |d loss| {worst:.2e}", out.samples);
    assert!(worst <= 2e-5, "losses differ by {worst}");
    let gc: Vec<f32> = out.colour_grad.iter().flatten().copied().collect();
    close_rel("colour-corrected correction grad", &cgrad, &gc);
    close_rel("colour-corrected renderer grad", &rgrad, &g.read_renderer_grad().expect("read"));
    close_rel("colour-corrected volume grad", &vgrad, &g.read_scene_grad(0).expect("read").0);
    // the corrections matter: the uncorrected losses differ
    let plain = g.forward_backward(0, &gr, &tg, 0, AlphaBlend::Srgb, 0.5, 4096, false).expect("pass");
    let moved = (0..n_rays).map(|i| (plain.ray_out[2 * i + 1][0] - out.ray_out[2 * i + 1][0]).abs()).fold(0.0f32, f32::max);
    assert!(moved > 1e-3 && plain.colour_grad.is_empty(), "corrections should change the loss: {moved}");
}
