//! The per-chunk pipeline shared by training and rendering, generic over the scalar so the whole
//! chain (gather -> MLP -> compositing -> loss) has an f64 finite-difference test.
//!
//! A [`ChunkWork`] holds every buffer for one chunk of rays and keeps its capacity between uses, so
//! steady-state work allocates nothing per sample.

use super::composite::{composite_backward, composite_colors, transmittance_scan};
use super::march::SamplePoint;
use crate::math::composite::Composited;
use crate::math::sh::sh_encode;
use crate::math::Real;
use crate::renderer::mlp::Weights;
use crate::renderer::{GradMode, MlpBatch, FEATURES};
use crate::volume::gather_fixed;

/// Buffers and results for one chunk of rays.
#[derive(Clone, Debug, Default)]
pub struct ChunkWork<T> {
    /// Marched samples, ray after ray; `ray_start[r]..ray_start[r+1]` belong to ray `r`.
    pub points: Vec<SamplePoint>,
    pub ray_start: Vec<u32>,
    /// Unit ray directions (for the SH encoding) and backgrounds, per ray.
    pub dirs: Vec<[f32; 3]>,
    pub bg: Vec<[T; 3]>,
    pub mlp: MlpBatch<T>,
    /// Live samples after termination: `live_start[r]..live_start[r+1]` per ray, and their points.
    pub live_start: Vec<u32>,
    pub live_points: Vec<SamplePoint>,
    pub outputs: Vec<Composited<T>>,
    trans: Vec<T>,
    weight: Vec<T>,
    keep: Vec<bool>,
    delta: Vec<T>,
    t: Vec<T>,
    tau_sum: Vec<T>,
    dsigma: Vec<T>,
    drgb: Vec<[T; 3]>,
}

impl<T: Real> ChunkWork<T> {
    /// Start a chunk: clear rays and samples.
    pub fn clear(&mut self) {
        self.points.clear();
        self.ray_start.clear();
        self.ray_start.push(0);
        self.dirs.clear();
        self.bg.clear();
    }

    /// Register one ray whose samples were just appended to `points`.
    pub fn push_ray(&mut self, dir: [f32; 3], bg: [T; 3]) {
        self.dirs.push(dir);
        self.bg.push(bg);
        self.ray_start.push(self.points.len() as u32);
    }

    pub fn ray_count(&self) -> usize {
        self.dirs.len()
    }

    /// Live samples (those the MLP's colour head and backward saw).
    pub fn live_count(&self) -> usize {
        self.live_points.len()
    }

    /// Forward: features, density, termination, colour, compositing -> `outputs` (one per ray).
    pub fn forward(&mut self, w: &Weights<T>, volume: &[T], res: usize) {
        let n = self.points.len();
        let rays = self.ray_count();
        let m = &mut self.mlp;
        m.feat.clear();
        m.feat.extend(self.points.iter().map(|p| gather_fixed::<T, FEATURES>(volume, res, [T::c(p.p_grid[0] as f64), T::c(p.p_grid[1] as f64), T::c(p.p_grid[2] as f64)])));
        m.ray_of.clear();
        for r in 0..rays {
            let cnt = (self.ray_start[r + 1] - self.ray_start[r]) as usize;
            m.ray_of.extend(std::iter::repeat_n(r as u32, cnt));
        }
        m.density_forward(w);
        // termination per ray
        self.trans.resize(n, T::zero());
        self.weight.resize(n, T::zero());
        self.delta.clear();
        self.delta.extend(self.points.iter().map(|p| T::c(p.delta as f64)));
        self.t.clear();
        self.t.extend(self.points.iter().map(|p| T::c(p.t as f64)));
        self.keep.clear();
        self.keep.resize(n, false);
        self.tau_sum.clear();
        self.live_start.clear();
        self.live_start.push(0);
        self.live_points.clear();
        let mut live_total = 0usize;
        for r in 0..rays {
            let (a, b) = (self.ray_start[r] as usize, self.ray_start[r + 1] as usize);
            let (live, tau) = transmittance_scan(&m.sigma[a..b], &self.delta[a..b], &mut self.trans[a..b], &mut self.weight[a..b]);
            self.keep[a..a + live].fill(true);
            self.tau_sum.push(tau);
            // compact in place: the live prefix moves to `live_total`
            self.trans.copy_within(a..a + live, live_total);
            self.weight.copy_within(a..a + live, live_total);
            self.delta.copy_within(a..a + live, live_total);
            self.t.copy_within(a..a + live, live_total);
            self.live_points.extend_from_slice(&self.points[a..a + live]);
            live_total += live;
            self.live_start.push(live_total as u32);
        }
        m.retain(&self.keep);
        // colour of live samples
        m.sh.clear();
        m.sh.extend(self.dirs.iter().map(|d| sh_encode([T::c(d[0] as f64), T::c(d[1] as f64), T::c(d[2] as f64)])));
        m.ray_bias.clear();
        m.ray_bias.extend(m.sh.iter().map(|s| w.ray_bias(s)));
        m.color_forward(w);
        self.outputs.clear();
        for r in 0..rays {
            let (a, b) = (self.live_start[r] as usize, self.live_start[r + 1] as usize);
            self.outputs.push(composite_colors(&self.weight[a..b], &m.rgb[a..b], &self.t[a..b], self.tau_sum[r], self.bg[r]));
        }
    }

    /// Backward from `d_rgb[r] = dL / d rgb_r`: fills `mlp.dfeat` (per live sample, matching
    /// `live_points`) and the renderer gradient according to `mode`.
    pub fn backward(&mut self, w: &Weights<T>, d_rgb: &[[T; 3]], grad: &mut [T], mode: GradMode) {
        let n = self.live_points.len();
        self.dsigma.resize(n, T::zero());
        self.drgb.resize(n, [T::zero(); 3]);
        let rays = self.ray_count();
        let m = &mut self.mlp;
        for r in 0..rays {
            let (a, b) = (self.live_start[r] as usize, self.live_start[r + 1] as usize);
            composite_backward(
                &m.sigma[a..b],
                &self.delta[a..b],
                &self.trans[a..b],
                &self.weight[a..b],
                &m.rgb[a..b],
                self.outputs[r].transmittance,
                self.bg[r],
                d_rgb[r],
                &mut self.dsigma[a..b],
                &mut self.drgb[a..b],
            );
        }
        m.backward(w, &self.dsigma, &self.drgb, grad, mode);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Ray;
    use crate::dataset::Aabb;
    use crate::render::march::Marcher;
    use crate::renderer::{Renderer, RendererSpec};
    use crate::volume::{scatter_add, DenseVolume, Occupancy};
    use glam::Vec3;

    /// The whole pipeline for a few rays: loss = sum_r <u_r, rgb_r>; gradients w.r.t. volume values
    /// and renderer parameters against central differences, all in f64.
    #[test]
    fn whole_pipeline_gradients_match_fd_f64() {
        let res = 5;
        let b = Aabb::cube(1.0);
        let vol32 = DenseVolume::random(res, FEATURES, b, 1.0, 9);
        let vol: Vec<f64> = vol32.data.iter().map(|&v| v as f64).collect();
        let r: Renderer<f64> = Renderer::init(RendererSpec::default(), 5);
        let occ = Occupancy::full(4, b);
        let marcher = Marcher::new(b, res, 0.5, &occ, 1000);
        let rays = [
            Ray { origin: Vec3::new(0.1, 0.2, 3.0), dir: Vec3::new(0.05, -0.1, -1.0).normalize(), z_per_t: 1.0 },
            Ray { origin: Vec3::new(-3.0, 0.3, -0.2), dir: Vec3::new(1.0, 0.02, 0.1).normalize(), z_per_t: 1.0 },
            Ray { origin: Vec3::new(2.0, 2.0, 2.0), dir: Vec3::new(-1.0, -1.0, -1.0).normalize(), z_per_t: 1.0 },
        ];
        let u = [[1.0, -0.5, 0.3], [0.2, 0.9, -1.0], [-0.7, 0.1, 0.4]];
        let setup = |work: &mut ChunkWork<f64>| {
            work.clear();
            for (i, ray) in rays.iter().enumerate() {
                marcher.march(ray, 0.37, &mut work.points);
                work.push_ray(ray.dir.to_array(), [0.2, 0.5 * i as f64, 0.9]);
            }
        };
        let loss = |r: &Renderer<f64>, vol: &[f64]| -> f64 {
            let mut wk = ChunkWork::default();
            setup(&mut wk);
            wk.forward(&Weights::new(r), vol, res);
            wk.outputs.iter().zip(&u).map(|(o, u)| (0..3).map(|k| o.rgb[k] * u[k]).sum::<f64>()).sum()
        };
        let mut wk = ChunkWork::default();
        setup(&mut wk);
        let w = Weights::new(&r);
        wk.forward(&w, &vol, res);
        assert!(wk.live_count() >= 20, "{}", wk.live_count());
        let mut grad = vec![0.0; r.params.len()];
        wk.backward(&w, &u, &mut grad, GradMode::Overwrite);
        let mut gvol = vec![0.0; vol.len()];
        for (p, d) in wk.live_points.iter().zip(&wk.mlp.dfeat) {
            scatter_add(&mut gvol, res, FEATURES, [p.p_grid[0] as f64, p.p_grid[1] as f64, p.p_grid[2] as f64], d);
        }
        let h = 1e-6;
        let mut checked = 0;
        for idx in (0..vol.len()).step_by(37) {
            let mut vp = vol.clone();
            vp[idx] += h;
            let mut vm = vol.clone();
            vm[idx] -= h;
            let fd = (loss(&r, &vp) - loss(&r, &vm)) / (2.0 * h);
            assert!((fd - gvol[idx]).abs() < 1e-6 * (1.0 + fd.abs()), "vol[{idx}]: fd {fd} vs {}", gvol[idx]);
            checked += (fd != 0.0) as usize;
        }
        assert!(checked > 10, "only {checked} volume entries influence the loss");
        for idx in (0..r.params.len()).step_by(53) {
            let mut rp = r.clone();
            rp.params[idx] += h;
            let mut rm = r.clone();
            rm.params[idx] -= h;
            let fd = (loss(&rp, &vol) - loss(&rm, &vol)) / (2.0 * h);
            assert!((fd - grad[idx]).abs() < 1e-6 * (1.0 + fd.abs()), "param[{idx}]: fd {fd} vs {}", grad[idx]);
        }
    }
}
