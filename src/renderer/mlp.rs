//! Batched forward and backward of the renderer MLP (see the module docs of `renderer` for the
//! architecture). Forward fills an [`MlpBatch`] (the context); backward consumes it with a
//! [`GradMode`] for the weight gradients and always produces the feature gradients (for the volume).

use super::kernels::{col_sum_acc, gemm_at_b_acc, gemm_at_b_acc_transposed, gemm_rows, gemm_rows_dot, gemm_rows_then, transpose, Relu, ReluMask};
use super::{Layout, Renderer, COLOR_HIDDEN, FEATURES, GEO, HIDDEN};
use crate::math::activation::{density_activation, density_activation_grad, sigmoid, sigmoid_grad_from_output};
use crate::math::sh::SH_COEFFS;
use crate::math::Real;

/// What backward does with weight gradients.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GradMode {
    /// Do not compute them (frozen renderer): saves about a third of the backward work.
    Skip,
    /// Replace the gradient buffer.
    Overwrite,
    /// Add into the gradient buffer (multi-batch / multi-scene accumulation).
    Accumulate,
}

fn rows<T, const N: usize>(s: &[T]) -> &[[T; N]] {
    let (c, rest) = s.as_chunks::<N>();
    debug_assert!(rest.is_empty());
    c
}

fn rows_mut<T, const N: usize>(s: &mut [T]) -> &mut [[T; N]] {
    let (c, rest) = s.as_chunks_mut::<N>();
    debug_assert!(rest.is_empty());
    c
}

fn row<T: Copy, const N: usize>(s: &[T]) -> [T; N] {
    std::array::from_fn(|i| s[i])
}

/// Weights unpacked for one step, with the transposes backward needs.
#[derive(Clone, Debug)]
pub struct Weights<T> {
    pub view_dependent: bool,
    w1: Vec<[T; HIDDEN]>,
    b1: [T; HIDDEN],
    w2: Vec<[T; GEO]>,
    b2: [T; GEO],
    w3g: Vec<[T; COLOR_HIDDEN]>,
    w3s: Vec<[T; COLOR_HIDDEN]>,
    b3: [T; COLOR_HIDDEN],
    b4: [T; 3],
    w1t: Vec<[T; FEATURES]>,
    w2t: Vec<[T; HIDDEN]>,
    w3gt: Vec<[T; GEO]>,
    w4t: Vec<[T; COLOR_HIDDEN]>,
}

impl<T: Real> Weights<T> {
    pub fn new(r: &Renderer<T>) -> Self {
        let l = Layout::new();
        let p = &r.params;
        let w1 = rows::<T, HIDDEN>(&p[l.w1.clone()]).to_vec();
        let w2 = rows::<T, GEO>(&p[l.w2.clone()]).to_vec();
        let w3g = rows::<T, COLOR_HIDDEN>(&p[l.w3g.clone()]).to_vec();
        let w4 = rows::<T, 3>(&p[l.w4.clone()]).to_vec();
        let mut w1t = vec![[T::zero(); FEATURES]; HIDDEN];
        transpose::<T, FEATURES, HIDDEN>(&w1, &mut w1t);
        let mut w2t = vec![[T::zero(); HIDDEN]; GEO];
        transpose::<T, HIDDEN, GEO>(&w2, &mut w2t);
        let mut w3gt = vec![[T::zero(); GEO]; COLOR_HIDDEN];
        transpose::<T, GEO, COLOR_HIDDEN>(&w3g, &mut w3gt);
        let mut w4t = vec![[T::zero(); COLOR_HIDDEN]; 3];
        transpose::<T, COLOR_HIDDEN, 3>(&w4, &mut w4t);
        Self {
            view_dependent: r.spec.view_dependent,
            w1,
            b1: row(&p[l.b1.clone()]),
            w2,
            b2: row(&p[l.b2.clone()]),
            w3g,
            w3s: rows::<T, COLOR_HIDDEN>(&p[l.w3s.clone()]).to_vec(),
            b3: row(&p[l.b3.clone()]),
            b4: row(&p[l.b4.clone()]),
            w1t,
            w2t,
            w3gt,
            w4t,
        }
    }

    /// Per-ray colour bias `b3 + W3s^T sh` (just `b3` when view-independent).
    pub fn ray_bias(&self, sh: &[T; SH_COEFFS]) -> [T; COLOR_HIDDEN] {
        let mut b = self.b3;
        if self.view_dependent {
            for (k, wk) in self.w3s.iter().enumerate() {
                for o in 0..COLOR_HIDDEN {
                    b[o] = sh[k].mul_add(wk[o], b[o]);
                }
            }
        }
        b
    }
}

/// The density head on a batch of features: `sigma` per feature (a one-off batch; hot paths keep
/// their own [`MlpBatch`]).
pub fn densities<T: Real>(w: &Weights<T>, feats: &[[T; FEATURES]]) -> Vec<T> {
    let mut m = MlpBatch::default();
    m.feat.extend_from_slice(feats);
    m.density_forward(w);
    m.sigma
}

/// Forward context for a batch of samples. Buffers keep their capacity between uses.
#[derive(Clone, Debug, Default)]
pub struct MlpBatch<T> {
    /// Interpolated features, `[N][F]`.
    pub feat: Vec<[T; FEATURES]>,
    pub h1: Vec<[T; HIDDEN]>,
    /// Density-head output; `g[0]` is the raw density.
    pub g: Vec<[T; GEO]>,
    /// `density_activation(g[0])`.
    pub sigma: Vec<T>,
    /// Ray of each sample (index into `ray_bias` / `sh`).
    pub ray_of: Vec<u32>,
    pub h3: Vec<[T; COLOR_HIDDEN]>,
    pub rgb: Vec<[T; 3]>,
    /// Per ray: SH of the direction and the folded colour bias.
    pub sh: Vec<[T; SH_COEFFS]>,
    pub ray_bias: Vec<[T; COLOR_HIDDEN]>,
    // backward scratch
    dz4: Vec<[T; 3]>,
    dh3: Vec<[T; COLOR_HIDDEN]>,
    dg: Vec<[T; GEO]>,
    dh1: Vec<[T; HIDDEN]>,
    dray: Vec<[T; COLOR_HIDDEN]>,
    /// Gradient w.r.t. `feat`, `[N][F]`, filled by backward.
    pub dfeat: Vec<[T; FEATURES]>,
}

impl<T: Real> MlpBatch<T> {
    /// Density head on all of `feat` -> `h1`, `g`, `sigma` (buffers sized to `feat`).
    pub fn density_forward(&mut self, w: &Weights<T>) {
        self.density_forward_from(w, 0);
    }

    /// Density head on `feat[start..]` only (earlier rows are kept): buffers grow to `feat.len()`.
    pub fn density_forward_from(&mut self, w: &Weights<T>, start: usize) {
        let n = self.feat.len();
        self.h1.resize(n, [T::zero(); HIDDEN]);
        self.g.resize(n, [T::zero(); GEO]);
        self.sigma.resize(n, T::zero());
        gemm_rows_then(&self.feat[start..], &w.w1, |_| w.b1, Relu, &mut self.h1[start..]);
        gemm_rows(&self.h1[start..], &w.w2, |_| w.b2, &mut self.g[start..]);
        for (s, g) in self.sigma[start..].iter_mut().zip(&self.g[start..]) {
            *s = density_activation(g[0]);
        }
    }

    /// Drop every sample from index `n` on (density-stage buffers).
    pub fn truncate(&mut self, n: usize) {
        self.feat.truncate(n);
        self.h1.truncate(n);
        self.g.truncate(n);
        self.sigma.truncate(n);
        self.ray_of.truncate(n);
    }

    /// Colour head for every sample (uses `g`, `ray_of`, `ray_bias`) -> `h3`, `rgb`.
    pub fn color_forward(&mut self, w: &Weights<T>) {
        let n = self.g.len();
        self.h3.resize(n, [T::zero(); COLOR_HIDDEN]);
        self.rgb.resize(n, [T::zero(); 3]);
        let (ray_of, ray_bias) = (&self.ray_of, &self.ray_bias);
        gemm_rows_then(&self.g, &w.w3g, |i| ray_bias[ray_of[i] as usize], Relu, &mut self.h3);
        gemm_rows_dot(&self.h3, &w.w4t, |_| w.b4, &mut self.rgb);
        for c in self.rgb.iter_mut() {
            for v in c.iter_mut() {
                *v = sigmoid(*v);
            }
        }
    }

    /// Backward from `dsigma[N]` and `drgb[N][3]`: fills `self.dfeat` and, unless `mode` is `Skip`,
    /// writes or adds the weight gradients into `grad` (flat, [`Layout`]).
    pub fn backward(&mut self, w: &Weights<T>, dsigma: &[T], drgb: &[[T; 3]], grad: &mut [T], mode: GradMode) {
        let n = self.g.len();
        let l = Layout::new();
        let want_w = mode != GradMode::Skip;
        if mode == GradMode::Overwrite {
            grad.fill(T::zero());
        }
        // L4: rgb = sigmoid(z4)
        self.dz4.clear();
        self.dz4.extend(drgb.iter().zip(&self.rgb).map(|(d, s)| std::array::from_fn(|k| d[k] * sigmoid_grad_from_output(s[k]))));
        if want_w {
            // narrow (O = 3) and wide (O > 16) weight gradients go through their transposes
            gemm_at_b_acc_transposed(&self.h3, &self.dz4, rows_mut::<T, 3>(&mut grad[l.w4.clone()]));
            col_sum_acc(&self.dz4, rows_mut::<T, 3>(&mut grad[l.b4.clone()]).first_mut().unwrap());
        }
        self.dh3.resize(n, [T::zero(); COLOR_HIDDEN]);
        gemm_rows_then(&self.dz4, &w.w4t, |_| [T::zero(); COLOR_HIDDEN], ReluMask(&self.h3), &mut self.dh3);
        if want_w {
            gemm_at_b_acc_transposed(&self.g, &self.dh3, rows_mut::<T, COLOR_HIDDEN>(&mut grad[l.w3g.clone()]));
            // per-ray sums of dh3 give the bias and SH-weight gradients
            self.dray.clear();
            self.dray.resize(self.ray_bias.len(), [T::zero(); COLOR_HIDDEN]);
            for (d, &r) in self.dh3.iter().zip(&self.ray_of) {
                let acc = &mut self.dray[r as usize];
                for o in 0..COLOR_HIDDEN {
                    acc[o] = acc[o] + d[o];
                }
            }
            col_sum_acc(&self.dray, rows_mut::<T, COLOR_HIDDEN>(&mut grad[l.b3.clone()]).first_mut().unwrap());
            if w.view_dependent {
                gemm_at_b_acc_transposed(&self.sh, &self.dray, rows_mut::<T, COLOR_HIDDEN>(&mut grad[l.w3s.clone()]));
            }
        }
        // g receives the colour path and the density path
        self.dg.resize(n, [T::zero(); GEO]);
        // d sigma / d g0 = density_activation_grad(g0) = exp(min(g0, X_MAX)), which is sigma itself
        let sigma = &self.sigma;
        debug_assert!(self.g.first().is_none_or(|g| density_activation_grad(g[0]) == sigma[0]));
        // the density path starts the row, so the kernel needs no epilogue that singles out column 0
        // (one made LLVM vectorise the whole K loop irregularly, 2x slower)
        let density_path = |i: usize| {
            let mut d = [T::zero(); GEO];
            d[0] = dsigma[i] * sigma[i];
            d
        };
        gemm_rows(&self.dh3, &w.w3gt, density_path, &mut self.dg);
        if want_w {
            gemm_at_b_acc(&self.h1, &self.dg, rows_mut::<T, GEO>(&mut grad[l.w2.clone()]));
            col_sum_acc(&self.dg, rows_mut::<T, GEO>(&mut grad[l.b2.clone()]).first_mut().unwrap());
        }
        self.dh1.resize(n, [T::zero(); HIDDEN]);
        gemm_rows_then(&self.dg, &w.w2t, |_| [T::zero(); HIDDEN], ReluMask(&self.h1), &mut self.dh1);
        if want_w {
            gemm_at_b_acc_transposed(&self.feat, &self.dh1, rows_mut::<T, HIDDEN>(&mut grad[l.w1.clone()]));
            col_sum_acc(&self.dh1, rows_mut::<T, HIDDEN>(&mut grad[l.b1.clone()]).first_mut().unwrap());
        }
        self.dfeat.resize(n, [T::zero(); FEATURES]);
        gemm_rows(&self.dh1, &w.w1t, |_| [T::zero(); FEATURES], &mut self.dfeat);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::sh::sh_encode;
    use crate::renderer::RendererSpec;

    /// Scalar loss of a batch: sum_i a_i sigma_i + sum_i <b_i, rgb_i>.
    fn loss(r: &Renderer<f64>, feat: &[[f64; FEATURES]], dirs: &[[f64; 3]], a: &[f64], b: &[[f64; 3]]) -> f64 {
        let w = Weights::new(r);
        let mut m = MlpBatch::default();
        m.feat = feat.to_vec();
        m.sh = dirs.iter().map(|d| sh_encode(*d)).collect();
        m.ray_bias = m.sh.iter().map(|s| w.ray_bias(s)).collect();
        m.ray_of = (0..feat.len() as u32).map(|i| i % dirs.len() as u32).collect();
        m.density_forward(&w);
        m.color_forward(&w);
        (0..feat.len()).map(|i| a[i] * m.sigma[i] + (0..3).map(|k| b[i][k] * m.rgb[i][k]).sum::<f64>()).sum()
    }

    #[test]
    fn gradients_match_finite_differences_f64() {
        for spec in [RendererSpec { view_dependent: true }, RendererSpec { view_dependent: false }] {
            let r: Renderer<f64> = Renderer::init(spec, 3);
            let n = 7;
            let feat: Vec<[f64; FEATURES]> = (0..n).map(|i| std::array::from_fn(|c| ((i * 16 + c) as f64 * 0.7).sin())).collect();
            let dirs = [[0.0, 0.6, 0.8], [1.0, 0.0, 0.0], [-0.48, 0.6, -0.64]];
            let a: Vec<f64> = (0..n).map(|i| 0.3 - 0.1 * i as f64).collect();
            let b: Vec<[f64; 3]> = (0..n).map(|i| [1.0, -0.5, 0.25 * i as f64]).collect();
            let w = Weights::new(&r);
            let mut m = MlpBatch::default();
            m.feat = feat.clone();
            m.sh = dirs.iter().map(|d| sh_encode(*d)).collect();
            m.ray_bias = m.sh.iter().map(|s| w.ray_bias(s)).collect();
            m.ray_of = (0..n as u32).map(|i| i % 3).collect();
            m.density_forward(&w);
            m.color_forward(&w);
            let mut grad = vec![7.0; r.params.len()];
            m.backward(&w, &a, &b, &mut grad, GradMode::Overwrite);
            let l = Layout::new();
            let h = 1e-6;
            // every parameter block, a few entries each
            for (name, range, _) in l.blocks() {
                for idx in range.clone().step_by((range.len() / 5).max(1)) {
                    if name == "w3s" && !spec.view_dependent {
                        assert_eq!(grad[idx], 0.0);
                        continue;
                    }
                    let mut rp = r.clone();
                    rp.params[idx] += h;
                    let mut rm = r.clone();
                    rm.params[idx] -= h;
                    let fd = (loss(&rp, &feat, &dirs, &a, &b) - loss(&rm, &feat, &dirs, &a, &b)) / (2.0 * h);
                    assert!((fd - grad[idx]).abs() < 1e-6 * (1.0 + fd.abs()), "{name}[{idx}]: fd {fd} vs {}", grad[idx]);
                }
            }
            // features
            for i in [0, 3, 6] {
                for c in [0, 5, 15] {
                    let mut fp = feat.clone();
                    fp[i][c] += h;
                    let mut fm = feat.clone();
                    fm[i][c] -= h;
                    let fd = (loss(&r, &fp, &dirs, &a, &b) - loss(&r, &fm, &dirs, &a, &b)) / (2.0 * h);
                    assert!((fd - m.dfeat[i][c]).abs() < 1e-6 * (1.0 + fd.abs()), "feat[{i}][{c}]: {fd} vs {}", m.dfeat[i][c]);
                }
            }
            // accumulate adds, skip leaves the buffer alone
            let before = grad.clone();
            m.backward(&w, &a, &b, &mut grad, GradMode::Accumulate);
            assert!((grad[5] - 2.0 * before[5]).abs() < 1e-12);
            let mut g2 = vec![3.0; r.params.len()];
            m.backward(&w, &a, &b, &mut g2, GradMode::Skip);
            assert!(g2.iter().all(|&v| v == 3.0));
        }
    }
}
