//! Stiff and extreme rendering cases against closed forms (issue 5, part 1). Every case also runs
//! the backward pass and checks that outputs, feature gradients and renderer gradients are finite.
//!
//! The scenes use `render::analytic`: a pass-through renderer (density `exp(min(f0, 15))`, colour
//! `sigmoid(f1..f3)`) over volumes whose features depend on z only, so the exact answer is known.

#![allow(clippy::needless_range_loop)] // numeric checks index several arrays by one variable

use cnerf::camera::Ray;
use cnerf::dataset::Aabb;
use cnerf::math::activation::density_activation;
use cnerf::math::composite::{composite_reference, T_MIN};
use cnerf::render::analytic::{exact_composite, layered_volume, passthrough_renderer, slab_transmittance};
use cnerf::render::composite::{composite_backward, composite_colors, scan_step};
use cnerf::render::march::Marcher;
use cnerf::render::pipeline::ChunkWork;
use cnerf::renderer::mlp::Weights;
use cnerf::renderer::GradMode;
use cnerf::volume::Occupancy;
use glam::Vec3;

const RES: usize = 9;

fn unit_box() -> Aabb {
    Aabb::cube(1.0)
}

/// What one render of some rays gives.
struct Rendered {
    rgb: Vec<[f32; 3]>,
    opacity: Vec<f32>,
    depth: Vec<f32>,
    live: Vec<usize>,
}

/// Render `rays` through a layered volume with step `dt`, run backward with `d rgb = (1, -1, 0.5)`,
/// and assert every output and gradient is finite.
fn render(dens: &[f32], col: &[[f32; 3]], rays: &[Ray], dt: f32, max_samples: usize, bg: [f32; 3]) -> Rendered {
    let b = unit_box();
    let vol = layered_volume(dens.len(), b, dens, col);
    let r = passthrough_renderer::<f32>();
    let w = Weights::new(&r);
    let occ = Occupancy::full(4, b);
    let mut m = Marcher::new(b, dens.len(), 0.5, &occ, max_samples);
    m.dt = dt;
    let mut work = ChunkWork::<f32>::default();
    work.clear();
    for ray in rays {
        work.push_ray(*ray, 0.5, bg);
    }
    work.forward(&w, &vol.view(), &m);
    let mut grad = vec![0.0f32; r.params.len()];
    let d = vec![[1.0f32, -1.0, 0.5]; rays.len()];
    let d_tn = vec![bg[0] - bg[1] + 0.5 * bg[2]; rays.len()];
    work.backward(&w, &d, &d_tn, &mut grad, GradMode::Overwrite);
    for (i, o) in work.outputs.iter().enumerate() {
        assert!(o.rgb.iter().all(|v| v.is_finite()) && o.opacity.is_finite() && o.depth.is_finite() && o.transmittance.is_finite(), "ray {i}: non-finite output {o:?} (dt {dt})");
        assert!((0.0..=1.0).contains(&o.opacity), "ray {i}: opacity {} (dt {dt})", o.opacity);
    }
    assert!(work.mlp.dfeat.iter().flatten().all(|v| v.is_finite()), "non-finite feature gradient (dt {dt})");
    assert!(grad.iter().all(|v| v.is_finite()), "non-finite renderer gradient (dt {dt})");
    let live = (0..rays.len()).map(|r| (work.live_start[r + 1] - work.live_start[r]) as usize).collect();
    Rendered {
        rgb: work.outputs.iter().map(|o| o.rgb).collect(),
        opacity: work.outputs.iter().map(|o| o.opacity).collect(),
        depth: work.outputs.iter().map(|o| o.depth).collect(),
        live,
    }
}

fn down(x: f32, y: f32, z: f32) -> Ray {
    Ray { origin: Vec3::new(x, y, z), dir: Vec3::NEG_Z, z_per_t: 1.0 }
}

/// Homogeneous slab: `T = exp(-sigma L)` for densities from 0 to e^15 (inputs -1e4 .. 1e4) and steps
/// from one sample per ray (dt = L) to 1e5 samples per ray.
#[test]
fn homogeneous_slab_matches_exp_minus_sigma_l() {
    let inputs = [-1e4f32, (1e-8f32).ln(), (1e-3f32).ln(), (0.5f32).ln(), 0.0, (3.0f32).ln(), 5.0, 15.0, 1e4];
    let col = vec![[0.0f32; 3]; RES];
    for &x in &inputs {
        let dens = vec![x; RES];
        for (dt, n) in [(2.0f32, 1usize), (1.0, 2), (0.1, 20), (0.01, 200), (1e-3, 2000), (2e-5, 100_000)] {
            let rays = [down(0.3, -0.2, 5.0), down(-0.9, 0.9, 3.0)];
            let out = render(&dens, &col, &rays, dt, 200_000, [0.0; 3]);
            let exact = 1.0 - slab_transmittance(x as f64, 2.0);
            for (i, &op) in out.opacity.iter().enumerate() {
                // early termination stops at T < 1e-4; 1e5 f32 additions of tau cost ~1e-4 relative
                let tol = T_MIN + if n >= 10_000 { 5e-4 } else { 2e-6 };
                assert!((op as f64 - exact).abs() <= tol, "x={x} dt={dt}: opacity {op} vs exp form {exact}");
                if exact < 0.5 {
                    assert_eq!(out.live[i], n, "x={x} dt={dt}: {} samples, expected {n}", out.live[i]);
                }
                // colour 0.5 on black: rgb = 0.5 * opacity (the weights are summed in f32: with 1e5
                // samples of nearly equal weight the running sum drifts by ~1e-3 relative)
                let tol = if n >= 10_000 { 1e-3 * op } else { 1e-5 };
                assert!((out.rgb[i][0] - 0.5 * op).abs() <= tol, "x={x} dt={dt}: rgb {:?} opacity {op}", out.rgb[i]);
            }
        }
    }
}

/// Density 0 everywhere: the background comes through exactly; opacity and depth are 0.
#[test]
fn empty_volume_is_transparent() {
    let dens = vec![-1e4f32; RES];
    let col = vec![[1.0f32, -2.0, 3.0]; RES];
    let rays = [down(0.0, 0.0, 5.0), down(0.999, -0.999, 1.5), Ray { origin: Vec3::new(-3.0, 0.1, 0.2), dir: Vec3::new(1.0, 0.05, -0.02).normalize(), z_per_t: 1.0 }];
    for dt in [1e-3f32, 0.05, 1.0] {
        let out = render(&dens, &col, &rays, dt, 100_000, [0.2, 0.4, 0.6]);
        for i in 0..rays.len() {
            assert_eq!(out.rgb[i], [0.2, 0.4, 0.6]);
            assert_eq!(out.opacity[i], 0.0);
            assert_eq!(out.depth[i], 0.0);
        }
    }
}

/// An opaque wall (input -1e4 above, +1e4 below, switching midway between two z vertex planes):
/// opacity exactly 1, depth within one step of the wall, colour that of the wall.
#[test]
fn opaque_wall_depth_within_one_step() {
    let b = unit_box();
    let voxel = b.size().z / (RES - 1) as f32;
    for k in [1usize, 4, 6] {
        // vertices 0..=k are solid, k+1.. empty: f0 crosses the clamp halfway between them
        let dens: Vec<f32> = (0..RES).map(|z| if z <= k { 1e4 } else { -1e4 }).collect();
        let col = vec![[2.0f32, 0.0, -2.0]; RES];
        let z_wall = b.min.z + (k as f32 + 0.5) * voxel;
        for dt in [1e-4f32, 1e-3, 0.01, 0.1, 0.5] {
            let rays = [down(0.1, 0.2, 5.0), down(-0.5, 0.7, 20.0)];
            let out = render(&dens, &col, &rays, dt, 100_000, [1.0; 3]);
            for (i, ray) in rays.iter().enumerate() {
                let t_wall = ray.origin.z - z_wall;
                // opaque up to early termination: the march stops once T < T_MIN
                assert!(out.opacity[i] >= 1.0 - T_MIN as f32, "k={k} dt={dt}: opacity {}", out.opacity[i]);
                let depth = out.depth[i] / out.opacity[i];
                assert!((depth - t_wall).abs() <= dt + 2e-3 * voxel + 1e-5 * t_wall, "k={k} dt={dt}: depth {depth} vs wall at {t_wall}");
                let c = [1.0 / (1.0 + (-2.0f32).exp()), 0.5, 1.0 / (1.0 + 2.0f32.exp())];
                for q in 0..3 {
                    assert!((out.rgb[i][q] - c[q]).abs() < T_MIN as f32 + 1e-5, "k={k} dt={dt}: {:?}", out.rgb[i]);
                }
            }
        }
    }
}

/// A thin shell: one z vertex plane dense, the rest faint; rendered opacity and colour converge to
/// the exact integral (closed-form optical depth of the piecewise-linear field).
#[test]
fn thin_shell_matches_exact_integral() {
    let b = unit_box();
    let mut dens = vec![-6.0f32; RES];
    dens[5] = 4.0;
    let col: Vec<[f32; 3]> = (0..RES).map(|z| [z as f32 * 0.5 - 2.0, 1.0, -1.0]).collect();
    let rays = [down(0.0, 0.0, 4.0), Ray { origin: Vec3::new(-2.0, 0.3, 2.5), dir: Vec3::new(1.0, -0.1, -1.2).normalize(), z_per_t: 1.0 }];
    let mut last = f64::INFINITY;
    for dt in [0.05f32, 0.01, 2e-3] {
        let out = render(&dens, &col, &rays, dt, 100_000, [1.0; 3]);
        let mut err = 0.0f64;
        for (i, ray) in rays.iter().enumerate() {
            let (rgb, op) = exact_composite(b, &dens, &col, ray, [1.0; 3]);
            err = err.max((out.opacity[i] as f64 - op).abs());
            for q in 0..3 {
                err = err.max((out.rgb[i][q] as f64 - rgb[q]).abs());
            }
        }
        assert!(err < last, "dt={dt}: error {err} did not shrink (was {last})");
        last = err;
    }
    assert!(last < 2e-3, "thin shell error at dt 2e-3: {last}");
}

/// Zero-length rays, misses and degenerate directions: the background, opacity 0, no NaN.
#[test]
fn zero_length_and_degenerate_rays() {
    let dens = vec![2.0f32; RES];
    let col = vec![[0.0f32; 3]; RES];
    let s = std::f32::consts::FRAC_1_SQRT_2;
    let rays = [
        // leaves through a face from a point on it
        Ray { origin: Vec3::new(0.0, 0.0, 1.0), dir: Vec3::Z, z_per_t: 1.0 },
        // touches only the corner (1, 1, 1)
        Ray { origin: Vec3::new(0.0, 2.0, 1.0), dir: Vec3::new(s, -s, 0.0), z_per_t: 1.0 },
        // zero direction, inside and outside
        Ray { origin: Vec3::ZERO, dir: Vec3::ZERO, z_per_t: 1.0 },
        Ray { origin: Vec3::splat(3.0), dir: Vec3::ZERO, z_per_t: 1.0 },
        // parallel to a face, outside it
        Ray { origin: Vec3::new(1.0001, 0.0, 5.0), dir: Vec3::NEG_Z, z_per_t: 1.0 },
        // pointing away
        down(0.0, 0.0, -5.0),
    ];
    for dt in [1e-9f32, 1e-3, 1.0] {
        let out = render(&dens, &col, &rays, dt, 4096, [0.3, 0.3, 0.3]);
        for i in 0..rays.len() {
            assert!(out.opacity[i] <= 1e-3, "ray {i} dt={dt}: opacity {}", out.opacity[i]);
            assert!((out.rgb[i][0] - 0.3).abs() <= 1e-3, "ray {i} dt={dt}: {:?}", out.rgb[i]);
        }
    }
}

/// Rays along faces, edges and through corners, starting inside, and from very far away: the same
/// closed form as any other ray (`T = exp(-sigma L)` with the exact L).
#[test]
fn faces_edges_inside_and_far_cameras() {
    let x = (0.8f32).ln();
    let dens = vec![x; RES];
    let col = vec![[0.0f32; 3]; RES];
    let diag = Vec3::new(-1.0, -1.0, -1.0).normalize();
    let cases: Vec<(&str, Ray, f64)> = vec![
        ("on the +x face", down(1.0, 0.2, 5.0), 2.0),
        ("on the -x face", down(-1.0, -0.3, 5.0), 2.0),
        ("along an edge", down(1.0, 1.0, 5.0), 2.0),
        ("along an edge (min)", down(-1.0, -1.0, 3.0), 2.0),
        ("diagonal through two corners", Ray { origin: Vec3::splat(2.0), dir: diag, z_per_t: 1.0 }, 2.0 * 3f64.sqrt()),
        ("starting at the centre", down(0.0, 0.0, 0.0), 1.0),
        ("starting inside off-centre", Ray { origin: Vec3::new(0.5, -0.5, -0.5), dir: Vec3::X, z_per_t: 1.0 }, 0.5),
        ("far: 1e4", down(0.1, 0.2, 1e4), 2.0),
        ("far: 1e5", down(0.1, 0.2, 1e5), 2.0),
        ("far: 1e6", down(0.1, 0.2, 1e6), 2.0),
        ("far: 1e7", down(0.1, 0.2, 1e7), 2.0),
        ("far: 3e7 from below", Ray { origin: Vec3::new(-0.3, 0.4, -3e7), dir: Vec3::Z, z_per_t: 1.0 }, 2.0),
    ];
    let sigma = density_activation(x as f64);
    for dt in [0.5f32, 0.01, 1e-3] {
        let rays: Vec<Ray> = cases.iter().map(|c| c.1).collect();
        let out = render(&dens, &col, &rays, dt, 100_000, [0.0; 3]);
        for (i, (name, _, len)) in cases.iter().enumerate() {
            let exact = 1.0 - (-sigma * len).exp();
            // the marched length is a whole number of steps: within half a step of L
            let lo = 1.0 - (-sigma * (len - 0.5 * dt as f64).max(0.0)).exp();
            let hi = 1.0 - (-sigma * (len + 0.5 * dt as f64)).exp();
            let op = out.opacity[i] as f64;
            assert!(op >= lo - 1e-5 && op <= hi + 1e-5, "{name}, dt={dt}: opacity {op}, exact {exact} (bounds {lo}..{hi})");
        }
    }
    // oblique far rays against the exact integral along the same (f32) ray
    let b = unit_box();
    for d in [1e3f32, 1e5, 1e7] {
        let u = Vec3::new(0.3, -0.5, 0.8).normalize();
        let ray = Ray { origin: u * d, dir: -u, z_per_t: 1.0 };
        let out = render(&dens, &col, &[ray], 1e-3, 100_000, [0.0; 3]);
        let (_, op) = exact_composite(b, &dens, &col, &ray, [0.0; 3]);
        assert!((out.opacity[0] as f64 - op).abs() < 2e-3, "far oblique at {d}: {} vs {op}", out.opacity[0]);
    }
}

/// Step sizes from 1e-9 to 1: finite everywhere; a step too small for the per-ray sample cap ends
/// the ray at the cap (the samples taken are still correct).
#[test]
fn tiny_and_huge_steps_stay_finite() {
    let dens: Vec<f32> = (0..RES).map(|z| z as f32 - 4.0).collect();
    let col: Vec<[f32; 3]> = (0..RES).map(|z| [z as f32, -(z as f32), 0.1]).collect();
    let rays = [down(0.0, 0.0, 5.0), Ray { origin: Vec3::new(2.0, 2.0, 2.0), dir: Vec3::splat(-1.0).normalize(), z_per_t: 1.0 }];
    for dt in [1e-9f32, 1e-7, 1e-5, 1e-3, 0.1, 1.0] {
        let out = render(&dens, &col, &rays, dt, 4096, [1.0; 3]);
        for i in 0..rays.len() {
            assert!(out.live[i] <= 4096);
        }
    }
}

/// Densities from 1e-8 to 1e30 (beyond what the activation produces) straight into the compositing
/// kernels, with steps 1e-9 .. 1: outputs, weights and gradients finite; the homogeneous closed form.
#[test]
fn compositing_kernels_at_extreme_densities() {
    for sigma in [0.0f32, 1e-8, 1e-4, 1.0, 1e3, 1e6, 1e10, 1e20, 1e30] {
        for delta in [1e-9f32, 1e-6, 1e-3, 0.1, 1.0] {
            let n = 64;
            let mut tau = 0.0f32;
            let (mut tr, mut w, mut s, mut d) = (vec![], vec![], vec![], vec![]);
            for _ in 0..n {
                let Some((t, wt, ta)) = scan_step(tau, sigma, delta) else { break };
                tr.push(t);
                w.push(wt);
                s.push(sigma);
                d.push(delta);
                tau += ta;
            }
            let live = w.len();
            let rgb = vec![[0.25f32, 0.5, 1.0]; live];
            let t: Vec<f32> = (0..live).map(|i| (i as f32 + 0.5) * delta).collect();
            let c = composite_colors(&w, &rgb, &t, tau, [1.0; 3]);
            assert!(c.rgb.iter().all(|v| v.is_finite()) && c.opacity.is_finite() && c.depth.is_finite(), "sigma {sigma} delta {delta}: {c:?}");
            let exact = 1.0 - (-(sigma as f64) * delta as f64 * n as f64).exp();
            assert!((c.opacity as f64 - exact).abs() <= T_MIN + 1e-5 * exact, "sigma {sigma} delta {delta}: {} vs {exact}", c.opacity);
            let r = composite_reference(&vec![sigma; n], &vec![[0.25, 0.5, 1.0]; n], &vec![delta; n], &(0..n).map(|i| (i as f32 + 0.5) * delta).collect::<Vec<_>>(), [1.0; 3]);
            assert!((r.opacity - c.opacity).abs() < 1e-6);
            let (mut ds, mut dc) = (vec![0.0; live], vec![[0.0; 3]; live]);
            composite_backward(&s, &d, &tr, &w, &rgb, c.transmittance, 0.75, [1.0, -0.5, 0.25], &mut ds, &mut dc);
            assert!(ds.iter().all(|v| v.is_finite()) && dc.iter().flatten().all(|v| v.is_finite()), "sigma {sigma} delta {delta}: gradients {ds:?}");
        }
    }
}

/// Activation inputs of +-1e4 (and the f32 extremes) through the whole pipeline with random
/// features: outputs and gradients finite.
#[test]
fn random_extreme_features_stay_finite() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
    for trial in 0..20 {
        let scale = [1.0f32, 100.0, 1e4][trial % 3];
        let dens: Vec<f32> = (0..RES).map(|_| rng.random_range(-scale..=scale)).collect();
        let col: Vec<[f32; 3]> = (0..RES).map(|_| [rng.random_range(-scale..=scale), rng.random_range(-scale..=scale), rng.random_range(-scale..=scale)]).collect();
        let rays: Vec<Ray> = (0..16)
            .map(|_| {
                let o = Vec3::new(rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0));
                let t = Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
                Ray { origin: o, dir: (t - o).normalize_or_zero(), z_per_t: 1.0 }
            })
            .collect();
        render(&dens, &col, &rays, [1e-3f32, 0.05, 0.7][trial % 3], 8192, [0.5; 3]);
    }
}

/// Rendered colour converges to the exact integral as the step shrinks (second order, midpoint
/// samples, down to the f32 floor near 1e-6); this is the table `cnerf bench --convergence` prints.
/// (Between 16 and 256 steps the mean error is not monotone: steps near the voxel size alias with
/// the kinks of the trilinear field; the coarse-to-fine trend is what is asserted.)
#[test]
fn colour_converges_as_the_step_shrinks() {
    let rows = cnerf::render::analytic::convergence(&[4, 16, 256, 1024], 32);
    for w in rows.windows(2) {
        assert!(w[1].mean_abs_error < w[0].mean_abs_error, "{rows:?}");
    }
    assert!(rows[3].mean_abs_error < rows[1].mean_abs_error / 50.0, "{rows:?}");
    assert!(rows[3].mean_abs_error < 1e-5 && rows[3].max_abs_error < 3e-5, "{rows:?}");
}

/// The range guarantee behind `math::VALUE_ABS_MAX`: renderer parameters and features anywhere in
/// ±1e4 (random signs, and all at the bound) give finite outputs and gradients through the whole
/// MLP, compositing and backward.
#[test]
fn worst_case_magnitudes_stay_finite() {
    use cnerf::math::VALUE_ABS_MAX as M;
    use cnerf::renderer::{Renderer, RendererSpec, FEATURES};
    use cnerf::volume::DenseVolume;
    use rand::{Rng, SeedableRng};
    let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
    let b = unit_box();
    for trial in 0..6 {
        let mut r: Renderer<f32> = Renderer::init(RendererSpec { view_dependent: trial % 2 == 0 }, trial);
        for p in &mut r.params {
            *p = if trial < 2 { M } else if trial < 4 { -M } else if rng.random() { M } else { -M };
        }
        let mut v = DenseVolume::random(5, FEATURES, b, M, trial);
        if trial < 2 {
            v.data.iter_mut().for_each(|x| *x = M);
        }
        let w = Weights::new(&r);
        let occ = Occupancy::full(4, b);
        let m = Marcher::new(b, 5, 0.5, &occ, 4096);
        let mut work = ChunkWork::<f32>::default();
        work.clear();
        for i in 0..32 {
            let a = i as f32 * 0.7;
            let o = Vec3::new(3.0 * a.cos(), 3.0 * a.sin(), (i as f32 * 0.37).sin());
            work.push_ray(Ray { origin: o, dir: (Vec3::new(0.1, -0.2, 0.05) - o).normalize(), z_per_t: 1.0 }, 0.5, [1.0; 3]);
        }
        work.forward(&w, &v.view(), &m);
        assert!(work.outputs.iter().all(|o| o.rgb.iter().all(|c| c.is_finite()) && o.opacity.is_finite() && o.depth.is_finite()), "trial {trial}");
        let mut grad = vec![0.0f32; r.params.len()];
        work.backward(&w, &vec![[1.0, -1.0, 1.0]; 32], &[1.0; 32], &mut grad, GradMode::Overwrite);
        assert!(work.mlp.dfeat.iter().flatten().all(|g| g.is_finite()), "trial {trial}: feature gradient");
        assert!(grad.iter().all(|g| g.is_finite()), "trial {trial}: renderer gradient");
    }
}

/// Gradients are right, not only finite, in the awkward geometries: f64 pipeline against central
/// differences for a far camera, a ray starting inside, and a ray along a face.
#[test]
fn gradients_match_finite_differences_in_awkward_geometry() {
    use cnerf::volume::scatter_add;
    let b = unit_box();
    let dens: Vec<f32> = (0..RES).map(|z| 1.5 - 0.4 * z as f32).collect();
    let col: Vec<[f32; 3]> = (0..RES).map(|z| [0.3 * z as f32 - 1.0, 0.5, -0.2 * z as f32]).collect();
    let vol32 = layered_volume(RES, b, &dens, &col);
    let vol: Vec<f64> = vol32.data.iter().map(|&x| x as f64).collect();
    let r = passthrough_renderer::<f64>();
    let w = Weights::new(&r);
    let occ = Occupancy::full(4, b);
    let mut m = Marcher::new(b, RES, 0.5, &occ, 10_000);
    m.dt = 0.05;
    let rays = [down(0.13, -0.21, 1e5), down(0.0, 0.1, 0.3), down(1.0, 0.4, 3.0), Ray { origin: Vec3::new(-0.2, 0.3, 0.1), dir: Vec3::new(0.3, -0.2, 1.0).normalize(), z_per_t: 1.0 }];
    let u = [0.7, -0.4, 0.9];
    let loss = |vol: &[f64]| -> f64 {
        let mut wk = ChunkWork::<f64>::default();
        wk.clear();
        for ray in &rays {
            wk.push_ray(*ray, 0.5, [0.2, 0.4, 0.6]);
        }
        wk.forward(&w, &cnerf::volume::GridView::dense(vol, RES, cnerf::renderer::FEATURES, b), &m);
        wk.outputs.iter().map(|o| (0..3).map(|k| u[k] * o.rgb[k]).sum::<f64>()).sum()
    };
    let mut wk = ChunkWork::<f64>::default();
    wk.clear();
    for ray in &rays {
        wk.push_ray(*ray, 0.5, [0.2, 0.4, 0.6]);
    }
    wk.forward(&w, &cnerf::volume::GridView::dense(&vol, RES, cnerf::renderer::FEATURES, b), &m);
    let mut grad = vec![0.0; r.params.len()];
    let d_tn = vec![0.2 * u[0] + 0.4 * u[1] + 0.6 * u[2]; rays.len()];
    wk.backward(&w, &vec![u; rays.len()], &d_tn, &mut grad, GradMode::Skip);
    let mut gvol = vec![0.0; vol.len()];
    for (p, d) in wk.points.iter().zip(&wk.mlp.dfeat) {
        scatter_add(&mut gvol, RES, cnerf::renderer::FEATURES, [p.p_grid[0] as f64, p.p_grid[1] as f64, p.p_grid[2] as f64], d);
    }
    let mut checked = 0;
    for idx in (0..vol.len()).step_by(7) {
        if idx % cnerf::renderer::FEATURES >= 4 {
            continue;
        }
        let h = 1e-6;
        let (mut vp, mut vm) = (vol.clone(), vol.clone());
        vp[idx] += h;
        vm[idx] -= h;
        let fd = (loss(&vp) - loss(&vm)) / (2.0 * h);
        assert!((fd - gvol[idx]).abs() <= 1e-6 * (1.0 + fd.abs()), "vol[{idx}]: fd {fd} vs {}", gvol[idx]);
        checked += (fd.abs() > 1e-9) as usize;
    }
    assert!(checked > 20, "only {checked} entries influence the loss");
}
