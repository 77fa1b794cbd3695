//! Speed measurements for `cnerf bench`: a speed probe (to see slow spells of a shared machine),
//! the machine's FMA peak, and the renderer MLP's throughput.

use crate::math::sh::sh_encode;
use crate::renderer::kernels::{gemm_rows, gemm_rows_dot, transpose};
use crate::renderer::mlp::Weights;
use crate::renderer::{GradMode, MlpBatch, Renderer, RendererSpec};
use rayon::prelude::*;
use std::time::Instant;

/// Single-thread GFLOP/s of a fixed 4096x64 @ 64x64 product (a short, repeatable probe). Its loop
/// is its own, not the renderer's kernels, so kernel changes do not move it.
pub fn speed_probe() -> f64 {
    let a: Vec<[f32; 64]> = (0..4096).map(|i| std::array::from_fn(|k| ((i + k) % 7) as f32 * 0.1)).collect();
    let b: Vec<[f32; 64]> = (0..64).map(|k| std::array::from_fn(|o| ((k * o) % 5) as f32 * 0.01)).collect();
    let mut c = vec![[0.0f32; 64]; 4096];
    let t = Instant::now();
    let reps = 40;
    for _ in 0..reps {
        probe_product(std::hint::black_box(&a), &b, &mut c);
    }
    std::hint::black_box(&c);
    (reps * 4096 * 64 * 64 * 2) as f64 / t.elapsed().as_secs_f64() / 1e9
}

/// `c = a b`, one output row at a time (vectorised over the 64 outputs).
#[inline(never)]
fn probe_product(a: &[[f32; 64]], b: &[[f32; 64]], c: &mut [[f32; 64]]) {
    for (an, cn) in a.iter().zip(c.iter_mut()) {
        let mut acc = [0.0f32; 64];
        for (s, bk) in an.iter().zip(b) {
            for o in 0..64 {
                acc[o] = s.mul_add(bk[o], acc[o]);
            }
        }
        *cn = acc;
    }
}

/// The widest FMA vector unit this CPU offers (detected at run time).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VectorIsa {
    /// x86-64 AVX-512F: 16 f32 lanes, 32 registers.
    Avx512,
    /// x86-64 AVX2 + FMA: 8 f32 lanes, 16 registers.
    Avx2Fma,
    /// AArch64 NEON: 4 f32 lanes.
    Neon,
    /// None of the above: the compiler's baseline.
    Baseline,
}

impl VectorIsa {
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Self::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                return Self::Avx2Fma;
            }
        }
        #[cfg(target_arch = "aarch64")]
        {
            return Self::Neon;
        }
        #[allow(unreachable_code)]
        Self::Baseline
    }

    /// f32 lanes per vector.
    pub fn lanes(self) -> usize {
        match self {
            Self::Avx512 => 16,
            Self::Avx2Fma => 8,
            Self::Neon => 4,
            Self::Baseline => 4,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Avx512 => "AVX-512F (16 lanes)",
            Self::Avx2Fma => "AVX2+FMA (8 lanes)",
            Self::Neon => "NEON (4 lanes)",
            Self::Baseline => "baseline SIMD",
        }
    }
}

/// `iters` rounds of FMAs on independent accumulators in registers: 12 AVX2 vectors (of 16
/// registers; two FMA units with 4-cycle latency need 8 in flight), 24 AVX-512 vectors (of 32), or
/// portable arrays elsewhere. Returns the FLOPs done and a sum to keep them live.
fn fma_chains(isa: VectorIsa, iters: u64, seed: f32) -> (u64, f32) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::*;
        if isa == VectorIsa::Avx2Fma {
            #[target_feature(enable = "avx2,fma")]
            fn run(iters: u64, seed: f32) -> f32 {
                let x = _mm256_set1_ps(std::hint::black_box(0.999_999));
                let y = _mm256_set1_ps(std::hint::black_box(1e-7));
                let mut a = [_mm256_set1_ps(seed); 12];
                for _ in 0..iters {
                    for v in a.iter_mut() {
                        *v = _mm256_fmadd_ps(*v, x, y);
                    }
                }
                let mut out = [0.0f32; 8];
                let s = a.iter().fold(_mm256_setzero_ps(), |s, v| _mm256_add_ps(s, *v));
                // SAFETY: `out` holds 8 f32, the width of the store.
                unsafe { _mm256_storeu_ps(out.as_mut_ptr(), s) };
                out.iter().sum()
            }
            // SAFETY: AVX2 and FMA were detected on this CPU.
            return (iters * 12 * 8 * 2, unsafe { run(iters, seed) });
        }
        if isa == VectorIsa::Avx512 {
            #[target_feature(enable = "avx512f")]
            fn run(iters: u64, seed: f32) -> f32 {
                let x = _mm512_set1_ps(std::hint::black_box(0.999_999));
                let y = _mm512_set1_ps(std::hint::black_box(1e-7));
                let mut a = [_mm512_set1_ps(seed); 24];
                for _ in 0..iters {
                    for v in a.iter_mut() {
                        *v = _mm512_fmadd_ps(*v, x, y);
                    }
                }
                let s = a.iter().fold(_mm512_setzero_ps(), |s, v| _mm512_add_ps(s, *v));
                _mm512_reduce_add_ps(s)
            }
            // SAFETY: AVX-512F was detected on this CPU.
            return (iters * 24 * 16 * 2, unsafe { run(iters, seed) });
        }
    }
    let _ = isa;
    let (x, y) = (std::hint::black_box(0.999_999f32), std::hint::black_box(1e-7f32));
    let mut a = [[seed; 4]; 8];
    for _ in 0..iters {
        for v in a.iter_mut().flatten() {
            *v = v.mul_add(x, y);
        }
    }
    (iters * 8 * 4 * 2, a.iter().flatten().sum())
}

/// Rounds of [`fma_peak`]; the best counts.
pub const FMA_PEAK_ROUNDS: usize = 7;

/// Measured FMA peak over all threads, GFLOP/s, on the widest vector unit detected
/// ([`VectorIsa::detect`]; independent chains in registers, [`fma_chains`]): the best of
/// [`FMA_PEAK_ROUNDS`] rounds of about 40 ms each. One round (session 16 and before) started its
/// clock before the second thread woke and often caught a busy spell of this shared machine, so
/// it read below what the MLP reached (104–127 % "of peak").
pub fn fma_peak() -> (f64, VectorIsa) {
    let isa = VectorIsa::detect();
    let threads = rayon::current_num_threads();
    let iters = 8_000_000u64 * 8 / isa.lanes() as u64;
    let mut best = 0.0f64;
    for _ in 0..FMA_PEAK_ROUNDS {
        let t = Instant::now();
        let (flops, sum) = (0..threads).into_par_iter().map(|i| fma_chains(isa, iters, i as f32 * 1e-3)).reduce(|| (0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
        std::hint::black_box(sum);
        best = best.max(flops as f64 / t.elapsed().as_secs_f64() / 1e9);
    }
    (best, isa)
}

/// A batch of `n` samples with fixed pseudo-random features, `per_ray` consecutive samples per
/// ray (each ray with its own view direction), ready for the MLP's forward.
pub fn synthetic_batch(w: &Weights<f32>, n: usize, per_ray: usize) -> MlpBatch<f32> {
    let mut m = MlpBatch::default();
    m.feat = (0..n).map(|i| std::array::from_fn(|c| ((i * 16 + c) as f32 * 0.37).sin())).collect();
    m.sh = (0..n.div_ceil(per_ray)).map(|i| sh_encode([0.0f32, (i as f32).sin(), (i as f32).cos()])).collect();
    m.ray_bias = m.sh.iter().map(|s| w.ray_bias(s)).collect();
    m.ray_of = (0..n as u32).map(|i| i / per_ray as u32).collect();
    m
}

/// Renderer MLP forward + backward on batches of 256 samples on all threads:
/// (samples/s, GFLOP/s). FLOPs counted from the layer shapes.
pub fn mlp_throughput(mode: GradMode, seconds: f64) -> (f64, f64) {
    let r: Renderer<f32> = Renderer::init(RendererSpec::default(), 1);
    let w = Weights::new(&r);
    let n = 256;
    let threads = rayon::current_num_threads();
    let t = Instant::now();
    let total: usize = (0..threads)
        .into_par_iter()
        .map(|_| {
            let mut m = synthetic_batch(&w, n, 32);
            let ds = vec![0.1f32; n];
            let dr = vec![[0.1f32; 3]; n];
            let mut g = vec![0.0; r.params.len()];
            let mut done = 0;
            while t.elapsed().as_secs_f64() < seconds {
                for _ in 0..16 {
                    m.density_forward(&w);
                    m.color_forward(&w);
                    m.backward(&w, &ds, &dr, &mut g, mode);
                    done += n;
                }
            }
            done
        })
        .sum();
    let s = t.elapsed().as_secs_f64();
    let fwd = crate::renderer::flops_per_sample_forward() as f64;
    let factor = if mode == GradMode::Skip { 2.0 } else { 3.0 };
    (total as f64 / s, total as f64 * fwd * factor / s / 1e9)
}

/// One `[N][K] x [K][O] + bias` layer with the `gemm` crate (row-major, single thread): the bias is
/// written into `c` first and the product accumulated onto it.
fn gemm_crate_layer<const K: usize, const O: usize>(a: &[[f32; K]], b: &[[f32; O]], bias: &[f32; O], c: &mut [[f32; O]]) {
    for row in c.iter_mut() {
        *row = *bias;
    }
    let n = a.len();
    // SAFETY: the pointers span `n x K`, `K x O` and `n x O` row-major f32 buffers with the strides given.
    unsafe {
        gemm::gemm(
            n,
            O,
            K,
            c.as_mut_ptr() as *mut f32,
            1,
            O as isize,
            true,
            a.as_ptr() as *const f32,
            1,
            K as isize,
            b.as_ptr() as *const f32,
            1,
            O as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

fn layer_rate<const K: usize, const O: usize>(n: usize, crate_gemm: bool, reps: usize) -> (f64, f32) {
    let a: Vec<[f32; K]> = (0..n).map(|i| std::array::from_fn(|k| ((i * 3 + k) % 11) as f32 * 0.1 - 0.5)).collect();
    let b: Vec<[f32; O]> = (0..K).map(|k| std::array::from_fn(|o| ((k * 7 + o) % 5) as f32 * 0.02)).collect();
    let bias: [f32; O] = std::array::from_fn(|o| o as f32 * 0.01);
    let mut c = vec![[0.0f32; O]; n];
    // narrow outputs use the dot form on the transposed weights, as the MLP does
    let mut bt = vec![[0.0f32; K]; O];
    transpose::<f32, K, O>(&b, &mut bt);
    let t = Instant::now();
    for _ in 0..reps {
        if crate_gemm {
            gemm_crate_layer(std::hint::black_box(&a), &b, &bias, &mut c);
        } else if O < 8 {
            gemm_rows_dot(std::hint::black_box(&a), &bt, |_| bias, &mut c);
        } else {
            gemm_rows(std::hint::black_box(&a), &b, |_| bias, &mut c);
        }
    }
    let s = t.elapsed().as_secs_f64();
    ((reps * n * K * O * 2) as f64 / s / 1e9, c[n / 2][O / 2])
}

/// The renderer's layer shapes on the hand kernels and on the `gemm` crate, single thread,
/// alternating the two `rounds` times: per shape `(label, hand GFLOP/s, gemm GFLOP/s)` (medians).
pub fn gemm_vs_hand(n: usize, rounds: usize) -> Vec<(String, f64, f64)> {
    use crate::renderer::{COLOR_HIDDEN, FEATURES, GEO, HIDDEN};
    let reps = (2_000_000 / n).max(1);
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let mut out = vec![];
    macro_rules! shape {
        ($k:expr, $o:expr) => {{
            let (mut h, mut g) = (vec![], vec![]);
            for _ in 0..rounds {
                let (rh, vh) = layer_rate::<{ $k }, { $o }>(n, false, reps);
                let (rg, vg) = layer_rate::<{ $k }, { $o }>(n, true, reps);
                assert!((vh - vg).abs() <= 1e-4 * vh.abs().max(1.0), "gemm crate and hand kernel disagree: {vh} vs {vg}");
                h.push(rh);
                g.push(rg);
            }
            out.push((format!("{n}x{}x{}", $k, $o), median(h), median(g)));
        }};
    }
    shape!(FEATURES, HIDDEN);
    shape!(HIDDEN, GEO);
    shape!(GEO, COLOR_HIDDEN);
    shape!(COLOR_HIDDEN, 3);
    out
}

/// The MLP's backward kernels on their shapes (`n` rows, single thread, as `MlpBatch::backward`
/// calls them): per kernel `(label, GFLOP/s)`, median of `rounds`.
pub fn backward_kernels(n: usize, rounds: usize) -> Vec<(&'static str, f64)> {
    use crate::renderer::kernels::{gemm_at_b_acc, gemm_at_b_acc_transposed, gemm_rows_then, ReluMask};
    use crate::renderer::{COLOR_HIDDEN as C, FEATURES as F, GEO as G, HIDDEN as H};
    fn mat<const K: usize>(n: usize) -> Vec<[f32; K]> {
        (0..n).map(|i| std::array::from_fn(|k| ((i * 7 + k * 3) % 11) as f32 * 0.1 - 0.5)).collect()
    }
    let reps = (2_000_000 / n).max(1);
    let rate = |f: &mut dyn FnMut(), flops: usize| {
        let mut v: Vec<f64> = (0..rounds.max(1))
            .map(|_| {
                let t = Instant::now();
                for _ in 0..reps {
                    f();
                }
                (flops * reps) as f64 / t.elapsed().as_secs_f64() / 1e9
            })
            .collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let f = |k: usize, o: usize| 2 * n * k * o;
    let (h3, dz4, g, dh3, h1, dg, feat, dh1) = (mat::<C>(n), mat::<3>(n), mat::<G>(n), mat::<C>(n), mat::<H>(n), mat::<G>(n), mat::<F>(n), mat::<H>(n));
    let (w4t, w3gt, w2t, w1t) = (mat::<C>(3), mat::<G>(C), mat::<H>(G), mat::<F>(H));
    let (mut oc, mut og, mut oh, mut of) = (vec![[0.0f32; C]; n], vec![[0.0f32; G]; n], vec![[0.0f32; H]; n], vec![[0.0f32; F]; n]);
    let (mut d4, mut d3, mut d2, mut d1) = (vec![[0.0f32; 3]; C], vec![[0.0f32; C]; G], vec![[0.0f32; G]; H], vec![[0.0f32; H]; F]);
    let out = vec![
        ("dh3 = dz4 W4 (3->64, relu mask)", rate(&mut || gemm_rows_then(std::hint::black_box(&dz4), &w4t, |_| [0.0; C], ReluMask(&h3), &mut oc), f(3, C))),
        ("dg = dh3 W3g (64->16)", rate(&mut || crate::renderer::kernels::gemm_rows(std::hint::black_box(&dh3), &w3gt, |_| [0.0; G], &mut og), f(C, G))),
        ("dh1 = dg W2 (16->32, relu mask)", rate(&mut || gemm_rows_then(std::hint::black_box(&dg), &w2t, |_| [0.0; H], ReluMask(&h1), &mut oh), f(G, H))),
        ("dfeat = dh1 W1 (32->16)", rate(&mut || crate::renderer::kernels::gemm_rows(std::hint::black_box(&dh1), &w1t, |_| [0.0; F], &mut of), f(H, F))),
        ("dW4 += h3^T dz4 (64x3)", rate(&mut || gemm_at_b_acc_transposed(std::hint::black_box(&h3), &dz4, &mut d4), f(C, 3))),
        ("dW3g += g^T dh3 (16x64)", rate(&mut || gemm_at_b_acc_transposed(std::hint::black_box(&g), &dh3, &mut d3), f(G, C))),
        ("dW2 += h1^T dg (32x16)", rate(&mut || gemm_at_b_acc(std::hint::black_box(&h1), &dg, &mut d2), f(H, G))),
        ("dW1 += feat^T dh1 (16x32)", rate(&mut || gemm_at_b_acc_transposed(std::hint::black_box(&feat), &dh1, &mut d1), f(F, H))),
    ];
    std::hint::black_box((&oc, &og, &oh, &of, &d4, &d3, &d2, &d1));
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_fma_probe_runs_on_the_detected_unit_and_counts_its_flops() {
        let isa = super::VectorIsa::detect();
        assert!([4, 8, 16].contains(&isa.lanes()));
        let (flops, sum) = super::fma_chains(isa, 1000, 0.5);
        // chains x lanes x 2 FLOPs per FMA x iterations
        let chains: usize = match isa {
            super::VectorIsa::Avx2Fma => 12,
            super::VectorIsa::Avx512 => 24,
            _ => 8,
        };
        assert_eq!(flops, 1000 * chains as u64 * isa.lanes() as u64 * 2);
        // x -> 0.999999 x + 1e-7 from 0.5, 1000 times, summed over every lane of every chain
        let one = (0..1000).fold(0.5f64, |x, _| 0.999_999 * x + 1e-7);
        let want = one * (chains * isa.lanes()) as f64;
        assert!(((sum as f64) - want).abs() < 1e-3 * want, "{sum} vs {want}");
    }

    #[test]
    fn gemm_crate_and_hand_kernels_agree() {
        // the comparison itself asserts equal results on every shape
        let r = super::gemm_vs_hand(37, 1);
        assert_eq!(r.len(), 4);
        assert!(r.iter().all(|(_, h, g)| *h > 0.0 && *g > 0.0));
    }
}
