//! Scenes with closed-form answers, for the stability suite and the convergence report.
//!
//! - [`passthrough_renderer`]: a hand-set renderer whose density is `density_activation(f0)` and whose
//!   colour is `sigmoid(f1), sigmoid(f2), sigmoid(f3)` — the MLP passes features straight through
//!   (`x = relu(x) - relu(-x)`), so the rendered field is known exactly.
//! - [`layered_volume`]: a volume whose features depend on the z vertex index only; along any ray the
//!   field is piecewise linear in z, so optical depth has a closed form per piece.
//! - [`exact_composite`]: the volume-rendering integral of such a field along a ray, in f64 (closed-form
//!   optical depth, colour integrated with 4096 sub-steps per voxel crossing).
//! - [`convergence`]: rendered colour against the exact integral as the step shrinks, with run time.

use super::march::Marcher;
use super::pipeline::ChunkWork;
use crate::camera::Ray;
use crate::dataset::Aabb;
use crate::math::activation::{density_activation, sigmoid, DENSITY_X_MAX};
use crate::math::ray_box::ray_box_interval;
use crate::math::Real;
use crate::renderer::mlp::Weights;
use crate::renderer::{Layout, Renderer, RendererSpec, COLOR_HIDDEN, FEATURES, GEO, HIDDEN};
use crate::volume::{DenseVolume, Occupancy};
use glam::Vec3;
use std::time::Instant;

/// Density `density_activation(f0)`, colour `sigmoid(f1..f3)`, view-independent.
pub fn passthrough_renderer<T: Real>() -> Renderer<T> {
    let l = Layout::new();
    let mut p = vec![T::zero(); l.total];
    // h1[2c] = relu(f_c), h1[2c+1] = relu(-f_c) for c = 0..4; g_c = h1[2c] - h1[2c+1] = f_c
    for c in 0..4 {
        p[l.w1.start + c * HIDDEN + 2 * c] = T::one();
        p[l.w1.start + c * HIDDEN + 2 * c + 1] = -T::one();
        p[l.w2.start + (2 * c) * GEO + c] = T::one();
        p[l.w2.start + (2 * c + 1) * GEO + c] = -T::one();
    }
    // h3[2k] = relu(g_{k+1}), h3[2k+1] = relu(-g_{k+1}); logit_k = h3[2k] - h3[2k+1] = f_{k+1}
    for k in 0..3 {
        p[l.w3g.start + (k + 1) * COLOR_HIDDEN + 2 * k] = T::one();
        p[l.w3g.start + (k + 1) * COLOR_HIDDEN + 2 * k + 1] = -T::one();
        p[l.w4.start + (2 * k) * 3 + k] = T::one();
        p[l.w4.start + (2 * k + 1) * 3 + k] = -T::one();
    }
    Renderer { spec: RendererSpec { view_dependent: false }, id: "passthrough".into(), params: p }
}

/// A volume of resolution `res` over `scene_box` whose vertex `(x, y, z)` holds
/// `[density_input[z], colour_logit[z][0..3], 0, ...]`.
pub fn layered_volume(res: usize, scene_box: Aabb, density_input: &[f32], colour_logit: &[[f32; 3]]) -> DenseVolume {
    assert_eq!(density_input.len(), res);
    assert_eq!(colour_logit.len(), res);
    let mut v = DenseVolume::filled(res, FEATURES, scene_box, 0.0);
    for z in 0..res {
        for y in 0..res {
            for x in 0..res {
                let i = ((z * res + y) * res + x) * FEATURES;
                v.data[i] = density_input[z];
                v.data[i + 1..i + 4].copy_from_slice(&colour_logit[z]);
            }
        }
    }
    v
}

/// `int_0^len exp(min(a + (b - a) s / len, X_MAX)) ds`, exactly.
fn exp_linear_integral(a: f64, b: f64, len: f64) -> f64 {
    let m = DENSITY_X_MAX;
    if len <= 0.0 {
        return 0.0;
    }
    // split where the clamp starts
    if (a - m) * (b - m) < 0.0 {
        let s = len * (m - a) / (b - a);
        return exp_linear_integral(a, m, s) + exp_linear_integral(m, b, len - s);
    }
    if a >= m && b >= m {
        return m.exp() * len;
    }
    let d = b - a;
    if d.abs() < 1e-9 {
        // (e^b - e^a)/(b - a) -> e^a (1 + d/2 + d^2/6)
        a.exp() * (1.0 + 0.5 * d + d * d / 6.0) * len
    } else {
        // factor out the larger exponent: e^hi (1 - e^-(hi - lo)) / (hi - lo), no overflow or 0 * inf
        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
        hi.exp() * -(-(hi - lo)).exp_m1() / (hi - lo) * len
    }
}

/// Exact result of rendering a [`layered_volume`] (given by its per-z-vertex values) along `ray`, in
/// f64, on background `bg`. Returns `(rgb, opacity)`.
pub fn exact_composite(scene_box: Aabb, density_input: &[f32], colour_logit: &[[f32; 3]], ray: &Ray, bg: [f64; 3]) -> ([f64; 3], f64) {
    let res = density_input.len();
    let f = |v: Vec3| v.as_dvec3().to_array();
    let Some((t0, t1)) = ray_box_interval(f(ray.origin), f(ray.dir), f(scene_box.min), f(scene_box.max), 0.0) else {
        return (bg, 0.0);
    };
    let (oz, dz) = (ray.origin.z as f64, ray.dir.z as f64);
    let (zmin, zmax) = (scene_box.min.z as f64, scene_box.max.z as f64);
    let voxel = (zmax - zmin) / (res - 1) as f64;
    // grid-unit z along the ray
    let gz = |t: f64| ((oz + dz * t - zmin) / voxel).clamp(0.0, (res - 1) as f64);
    let lerp = |vals: &dyn Fn(usize) -> f64, g: f64| {
        let i = (g.floor() as usize).min(res - 2);
        let fr = g - i as f64;
        vals(i) * (1.0 - fr) + vals(i + 1) * fr
    };
    let dens = |i: usize| density_input[i] as f64;
    // break the interval where the ray crosses a z vertex plane, then integrate piece by piece
    let mut cuts = vec![t0, t1];
    if dz != 0.0 {
        for i in 0..res {
            let t = (zmin + i as f64 * voxel - oz) / dz;
            if t > t0 && t < t1 {
                cuts.push(t);
            }
        }
    }
    cuts.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let mut tau = 0.0f64;
    let mut rgb = [0.0f64; 3];
    const SUB: usize = 4096;
    for w in cuts.windows(2) {
        let (ta, tb) = (w[0], w[1]);
        let h = (tb - ta) / SUB as f64;
        for k in 0..SUB {
            let (sa, sb) = (ta + k as f64 * h, ta + (k + 1) as f64 * h);
            let (a, b) = (lerp(&dens, gz(sa)), lerp(&dens, gz(sb)));
            let dtau = exp_linear_integral(a, b, h);
            let gm = gz(0.5 * (sa + sb));
            let wgt = (-tau).exp() * -(-dtau).exp_m1();
            for (c, out) in rgb.iter_mut().enumerate() {
                *out += wgt * sigmoid(lerp(&|i| colour_logit[i][c] as f64, gm));
            }
            tau += dtau;
        }
    }
    let tn = (-tau).exp();
    for c in 0..3 {
        rgb[c] += tn * bg[c];
    }
    (rgb, -(-tau).exp_m1())
}

/// Exact optical depth of a constant density input `x` over length `len`: `density_activation(x) len`.
pub fn slab_transmittance(x: f64, len: f64) -> f64 {
    (-density_activation(x) * len).exp()
}

/// One row of the convergence report.
#[derive(Clone, Copy, Debug)]
pub struct ConvergenceRow {
    pub steps_per_ray: usize,
    /// Mean absolute colour error against the exact integral (over rays and channels).
    pub mean_abs_error: f64,
    pub max_abs_error: f64,
    /// Milliseconds to render all rays (forward only, one thread, best of 3).
    pub ms: f64,
    pub rays: usize,
}

/// The convergence scene: a 33^3 volume over `[-1, 1]^3` with a smooth density bump (peak optical
/// depth about 3 along z) and colour gradients, empty near the faces.
pub fn convergence_scene() -> (Aabb, Vec<f32>, Vec<[f32; 3]>) {
    let res = 33;
    let dens: Vec<f32> = (0..res)
        .map(|z| {
            let u = z as f32 / (res - 1) as f32 * 2.0 - 1.0;
            if u.abs() > 0.8 { -30.0 } else { 1.2 - 6.0 * (u - 0.1) * (u - 0.1) }
        })
        .collect();
    let col: Vec<[f32; 3]> = (0..res)
        .map(|z| {
            let u = z as f32 / (res - 1) as f32 * 2.0 - 1.0;
            [3.0 * u, -2.0 * u + 0.5, (4.0 * u).sin()]
        })
        .collect();
    (Aabb::cube(1.0), dens, col)
}

/// Render the convergence scene with `steps_per_ray` samples along the box diagonal direction family
/// (`rays` oblique rays through the box) and compare with [`exact_composite`].
pub fn convergence(steps: &[usize], rays: usize) -> Vec<ConvergenceRow> {
    let (b, dens, col) = convergence_scene();
    let res = dens.len();
    let vol = layered_volume(res, b, &dens, &col);
    let r = passthrough_renderer::<f32>();
    let w = Weights::new(&r);
    let occ = Occupancy::full(1, b);
    let bundle: Vec<Ray> = (0..rays)
        .map(|i| {
            let a = i as f32 / rays as f32 * std::f32::consts::TAU;
            let o = Vec3::new(0.4 * a.cos(), 0.4 * a.sin(), 3.0);
            let d = Vec3::new(0.15 * (2.0 * a).sin(), 0.15 * (3.0 * a).cos(), -1.0).normalize();
            Ray { origin: o, dir: d, z_per_t: 1.0 }
        })
        .collect();
    let bg = [1.0f64, 1.0, 1.0];
    let exact: Vec<[f64; 3]> = bundle.iter().map(|ray| exact_composite(b, &dens, &col, ray, bg).0).collect();
    let mut out = vec![];
    for &n in steps {
        // the central ray crosses the box (length 2) in n steps
        let mut m = Marcher::new(b, res, 0.5, &occ, n.saturating_mul(2).max(16));
        m.dt = 2.0 / n as f32;
        let mut work = ChunkWork::<f32>::default();
        // best of 3 (the machine may be shared)
        let mut ms = f64::INFINITY;
        for _ in 0..3 {
            let t = Instant::now();
            work.clear();
            for ray in &bundle {
                work.push_ray(*ray, 0.5, [1.0; 3]);
            }
            work.forward(&w, &vol.view(), &m);
            ms = ms.min(t.elapsed().as_secs_f64() * 1e3);
        }
        let mut sum = 0.0;
        let mut max = 0.0f64;
        for (o, e) in work.outputs.iter().zip(&exact) {
            for c in 0..3 {
                let d = (o.rgb[c] as f64 - e[c]).abs();
                sum += d;
                max = max.max(d);
            }
        }
        out.push(ConvergenceRow { steps_per_ray: n, mean_abs_error: sum / (3 * rays) as f64, max_abs_error: max, ms, rays });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passthrough_renderer_passes_features_through() {
        let r = passthrough_renderer::<f64>();
        let w = Weights::new(&r);
        let mut m = crate::renderer::MlpBatch::<f64>::default();
        let mut f = [0.0f64; FEATURES];
        f[0] = -2.5;
        f[1] = 0.7;
        f[2] = -1.1;
        f[3] = 3.0;
        m.feat.push(f);
        m.ray_of.push(0);
        m.density_forward_from(&w, 0);
        assert!((m.sigma[0] - (-2.5f64).exp()).abs() < 1e-15);
        m.sh.push([0.0; 16]);
        m.ray_bias.push(w.ray_bias(&[0.0; 16]));
        m.color_forward(&w);
        for k in 0..3 {
            assert!((m.rgb[0][k] - sigmoid(f[k + 1])).abs() < 1e-15, "{k}: {:?}", m.rgb[0]);
        }
    }

    #[test]
    fn exp_linear_integral_matches_quadrature() {
        for (a, b, l) in [(0.0, 1.0, 2.0), (-3.0, 20.0, 0.5), (14.0, 16.0, 1.0), (-1e4, 1e4, 0.1), (2.0, 2.0, 3.0), (30.0, 40.0, 1.0)] {
            let n = 200_000;
            let h = l / n as f64;
            let q: f64 = (0..n).map(|i| (a + (b - a) * (i as f64 + 0.5) / n as f64).min(DENSITY_X_MAX).exp() * h).sum();
            let e = exp_linear_integral(a, b, l);
            assert!((e - q).abs() <= 1e-6 * q.abs().max(1.0), "({a},{b},{l}): {e} vs {q}");
        }
    }
}
