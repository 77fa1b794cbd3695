//! wgpu kernels against the CPU reference, on whatever adapter exists (llvmpipe in CI). Each test
//! prints a visible SKIPPED line when no adapter exists and fails when `CNERF_REQUIRE_GPU=1`.
//!
//! Tolerance (one for all render tests, [`RENDER_TOL`]): per pixel |rgb|, |opacity| within 2e-4 and
//! depth within 2e-4 of the scene size. The kernels mirror the CPU's operation order and fma use;
//! what differs is the device's exp / pow and its fma contraction of the rest.

use cnerf::backend::wgpu::render::{render_image, GpuScene};
use cnerf::backend::wgpu::test_context;
use cnerf::camera::{Camera, Intrinsics};
use cnerf::dataset::Aabb;
use cnerf::render::load::render_occupancy;
use cnerf::render::{render_image as cpu_render, RenderOptions};
use cnerf::renderer::mlp::Weights;
use cnerf::renderer::{Layout, Renderer, RendererSpec, FEATURES};
use cnerf::volume::{DenseVolume, Occupancy};
use glam::Vec3;

const RENDER_TOL: f32 = 2e-4;

fn camera(w: usize, h: usize, from: Vec3) -> Camera {
    Camera::look_at(Intrinsics::from_fov_x(w, h, 0.9), from, Vec3::new(0.05, -0.02, 0.03), Vec3::Z)
}

/// A random volume whose density has structure: feature 0 ramps along x so part of the box is empty.
fn scene(res: usize, seed: u64, density_bias: f32, view_dependent: bool) -> (Renderer, DenseVolume) {
    let b = Aabb::new(Vec3::new(-1.0, -0.8, -0.6), Vec3::new(1.0, 0.9, 0.7));
    let mut v = DenseVolume::random(res, FEATURES, b, 1.0, seed);
    for z in 0..res {
        for y in 0..res {
            for x in 0..res {
                let i = cnerf::volume::vertex_index(res, FEATURES, x, y, z, 0);
                v.data[i] += 4.0 * (x as f32 / (res - 1) as f32 - 0.5);
            }
        }
    }
    let mut r: Renderer = Renderer::init(RendererSpec { view_dependent }, seed + 1);
    r.params[Layout::new().b2.start] = density_bias;
    (r, v)
}

fn compare(name: &str, r: &Renderer, v: &DenseVolume, occ: &Occupancy, cam: &Camera) {
    compare_spp(name, r, v, occ, cam, 1)
}

fn compare_spp(name: &str, r: &Renderer, v: &DenseVolume, occ: &Occupancy, cam: &Camera, spp: usize) {
    compare_opts(name, r, v, occ, cam, &RenderOptions { spp, ..RenderOptions::default() })
}

fn compare_opts(name: &str, r: &Renderer, v: &DenseVolume, occ: &Occupancy, cam: &Camera, opts: &RenderOptions) {
    let Some(ctx) = test_context(name) else { return };
    let w = Weights::new(r);
    let opts = *opts;
    let cpu = cpu_render(cam, &w, &v.view(), occ, &opts);
    let scene = GpuScene::upload(&ctx, r, v, occ).expect("upload");
    let gpu = render_image(&ctx, &scene, cam, &opts).expect("render");
    let span = v.scene_box.size().length();
    let (mut worst, mut worst_z) = (0.0f32, 0.0f32);
    for i in 0..cpu.opacity.len() {
        for k in 0..3 {
            worst = worst.max((cpu.premultiplied[i][k] - gpu.premultiplied[i][k]).abs());
        }
        worst = worst.max((cpu.opacity[i] - gpu.opacity[i]).abs());
        let (a, b) = (cpu.z[i], gpu.z[i]);
        if a.is_finite() || b.is_finite() {
            // a pixel on the depth floor may flip between finite and +inf; compare the rest
            if a.is_finite() && b.is_finite() {
                worst_z = worst_z.max((a - b).abs() / span);
            } else {
                assert!((cpu.opacity[i] - cnerf::render::image::DEPTH_OPACITY_FLOOR).abs() < 1e-3, "{name}: pixel {i}: depth {a} vs {b}");
            }
        }
    }
    let ds = (cpu.samples as f64 - gpu.samples as f64).abs() / (cpu.samples.max(1) as f64);
    println!("{name}: {} px, max |d rgb/opacity| {worst:.2e}, max |d z|/size {worst_z:.2e}, samples cpu {} gpu {}", cpu.opacity.len(), cpu.samples, gpu.samples);
    assert!(worst <= RENDER_TOL, "{name}: colour/opacity differ by {worst}");
    assert!(worst_z <= RENDER_TOL, "{name}: depth differs by {worst_z} of the box size");
    assert!(ds <= 0.002, "{name}: live samples differ: cpu {} gpu {}", cpu.samples, gpu.samples);
}

#[test]
fn render_matches_cpu_small_and_large() {
    for (w, h, res, seed) in [(5usize, 5usize, 9usize, 1u64), (40, 30, 17, 2)] {
        let (r, v) = scene(res, seed, -1.0, true);
        let occ = render_occupancy(&v.view(), &Weights::new(&r));
        compare(&format!("render {w}x{h} at {res}^3"), &r, &v, &occ, &camera(w, h, Vec3::new(2.5, -2.0, 1.2)));
    }
}

#[test]
fn render_with_four_rays_per_pixel_matches_cpu() {
    let (r, v) = scene(17, 8, -1.0, true);
    let occ = render_occupancy(&v.view(), &Weights::new(&r));
    let cam = camera(21, 17, Vec3::new(2.2, 1.5, -1.8));
    compare_spp("render 21x17, 4 rays per pixel", &r, &v, &occ, &cam, 4);
    // and the box filter differs from one ray per pixel (the test would not notice a dropped spp)
    let w = Weights::new(&r);
    let one = cpu_render(&cam, &w, &v.view(), &occ, &RenderOptions::default());
    let four = cpu_render(&cam, &w, &v.view(), &occ, &RenderOptions { spp: 4, ..RenderOptions::default() });
    let d = one.opacity.iter().zip(&four.opacity).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(d > 1e-3, "4 rays per pixel should change edge pixels: max opacity change {d}");
}

#[test]
fn render_matches_cpu_view_independent_with_full_occupancy() {
    let (r, v) = scene(12, 3, 0.5, false);
    let occ = Occupancy::full(11, v.scene_box);
    compare("render view-independent, full occupancy", &r, &v, &occ, &camera(24, 20, Vec3::new(-2.2, 1.9, -1.4)));
}

#[test]
fn render_edge_cases_empty_and_opaque() {
    // empty: density ~ e^-40 everywhere -> opacity 0, depth +inf, colour 0
    let (r, v) = scene(8, 4, -40.0, true);
    let occ = Occupancy::full(7, v.scene_box);
    compare("render empty volume", &r, &v, &occ, &camera(16, 16, Vec3::new(0.0, -3.0, 0.5)));
    // opaque: the first sample terminates every ray that hits the box
    let (r, v) = scene(8, 5, 14.0, true);
    compare("render opaque volume", &r, &v, &occ, &camera(16, 16, Vec3::new(0.3, 0.2, 3.0)));
    // a camera inside the box, and rays along the axes (zero direction components)
    let cam = Camera::look_at(Intrinsics::from_fov_x(9, 9, 1.2), Vec3::new(0.1, 0.0, 0.0), Vec3::new(0.1, 0.0, -1.0), Vec3::Y);
    let (r, v) = scene(8, 6, -1.0, true);
    compare("render from inside the box", &r, &v, &occ, &cam);
}

#[test]
fn render_long_rays_match_cpu_sample_counts() {
    // transparent volume, every cell occupied: each ray keeps every sample (about 200 along x)
    let Some(ctx) = test_context("render long rays") else { return };
    let (mut r, v) = scene(65, 2, -1.0, true);
    r.params[Layout::new().b2.start] = -60.0;
    let occ = Occupancy::full(64, v.scene_box);
    let scene = GpuScene::upload(&ctx, &r, &v, &occ).expect("upload");
    // half-voxel steps (not the default): long rays of ~128 samples
    let opts = RenderOptions { step_per_voxel: 0.5, ..RenderOptions::default() };
    let m = cnerf::render::march::Marcher::new(v.scene_box, v.res, opts.step_per_voxel, &occ, 4096);
    for (o, d) in [(Vec3::new(0.0, 0.0, 3.0), Vec3::NEG_Z), (Vec3::new(3.0, 0.01, 0.02), Vec3::NEG_X), (Vec3::new(2.0, 2.0, 2.0), Vec3::new(-1.0, -0.9, -1.1).normalize())] {
        let ray = cnerf::camera::Ray { origin: o, dir: d, z_per_t: 1.0 };
        let n = m.march(&ray, 0.5, &mut vec![]);
        let g = cnerf::backend::wgpu::render::render_rays(&ctx, &scene, &[cnerf::backend::wgpu::render::gpu_ray(&ray, 0.5, [0.0; 3])], &opts).expect("render").out;
        assert_eq!(g[1][1] as usize, n, "ray {d}: samples");
        assert!(n > 90, "{n}");
    }
}

#[test]
fn render_of_a_contracted_volume_matches_cpu() {
    // an unbounded scene's grid: the inner box [-1, 1]^3 and a shell of k = 1 out to [-2, 2]^3,
    // density everywhere (the shell and the sky sample take part), cameras in the shell and beyond it
    let (r, mut v) = scene(17, 9, -4.0, true);
    v.scene_box = Aabb::cube(2.0);
    v.space = cnerf::volume::VolumeSpace::Contracted { shell: 1.0 };
    let occ = render_occupancy(&v.view(), &Weights::new(&r));
    let shell_cells = occ.occupied.iter().filter(|&&o| o).count();
    assert!(shell_cells > 0 && shell_cells < occ.occupied.len(), "the occupancy should skip part of the grid: {shell_cells} of {}", occ.occupied.len());
    for (name, from, opts) in [
        ("contracted, camera in the shell", Vec3::new(1.6, -1.2, 0.7), RenderOptions::default()),
        ("contracted, camera far out", Vec3::new(-9.0, 6.0, 4.0), RenderOptions::default()),
        ("contracted, no sky sample", Vec3::new(1.6, -1.2, 0.7), RenderOptions { sky: false, ..RenderOptions::default() }),
        ("contracted, shell within radius 3", Vec3::new(0.3, 1.4, -0.5), RenderOptions { within: 3.0, ..RenderOptions::default() }),
    ] {
        compare_opts(name, &r, &v, &occ, &camera(23, 19, from), &opts);
    }
    // the options change the picture (so the test would notice them dropped on the device)
    let w = Weights::new(&r);
    let cam = camera(23, 19, Vec3::new(1.6, -1.2, 0.7));
    let with_sky = cpu_render(&cam, &w, &v.view(), &occ, &RenderOptions::default());
    let no_sky = cpu_render(&cam, &w, &v.view(), &occ, &RenderOptions { sky: false, ..RenderOptions::default() });
    let d = with_sky.opacity.iter().zip(&no_sky.opacity).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(d > 1e-2, "the sky sample should add opacity: max change {d}");
}

#[test]
fn render_with_view_frames_matches_cpu() {
    // frames that turn by an angle growing along x about a tilted axis (an edit's output), some
    // vertices left at the identity, some stored with the opposite sign (the same rotation)
    let (r, mut v) = scene(17, 12, -1.0, true);
    let axis = Vec3::new(0.3, 0.2, 1.0).normalize();
    let frames: Vec<[f32; 4]> = (0..17 * 17 * 17)
        .map(|i| {
            let x = (i % 17) as f32 / 16.0;
            let q = glam::Quat::from_axis_angle(axis, 1.5 * x).to_array();
            match i % 7 {
                0 => cnerf::math::frame::IDENTITY_FRAME,
                3 => q.map(|c| -c),
                _ => q,
            }
        })
        .collect();
    v.frames = Some(frames);
    let occ = render_occupancy(&v.view(), &Weights::new(&r));
    let cam = camera(23, 19, Vec3::new(2.1, -1.7, 1.3));
    compare_opts("render 23x19 with view frames", &r, &v, &occ, &cam, &RenderOptions::default());
    // and the frames change the picture (the test would notice them dropped on the device)
    let w = Weights::new(&r);
    let with = cpu_render(&cam, &w, &v.view(), &occ, &RenderOptions::default());
    let plain = DenseVolume { frames: None, ..v.clone() };
    let without = cpu_render(&cam, &w, &plain.view(), &occ, &RenderOptions::default());
    let d = with.premultiplied.iter().zip(&without.premultiplied).flat_map(|(a, b)| (0..3).map(move |k| (a[k] - b[k]).abs())).fold(0.0f32, f32::max);
    assert!(d > 1e-2, "view frames should change the colour: max change {d}");
}
