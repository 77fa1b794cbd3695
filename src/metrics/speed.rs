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

/// Measured FMA peak over all threads, GFLOP/s (independent 16-wide FMA chains in registers).
pub fn fma_peak() -> f64 {
    let threads = rayon::current_num_threads();
    let iters = 20_000_000u64 / 16;
    let t = Instant::now();
    let sum: f32 = (0..threads)
        .into_par_iter()
        .map(|i| {
            let mut acc = [[i as f32 * 1e-3; 16]; 12];
            let (x, y) = (std::hint::black_box(0.999_999f32), std::hint::black_box(1e-7f32));
            for _ in 0..iters {
                for a in acc.iter_mut() {
                    for v in a.iter_mut() {
                        *v = v.mul_add(x, y);
                    }
                }
            }
            acc.iter().flatten().sum::<f32>()
        })
        .sum();
    std::hint::black_box(sum);
    (threads as u64 * iters * 12 * 16 * 2) as f64 / t.elapsed().as_secs_f64() / 1e9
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

#[cfg(test)]
mod tests {
    #[test]
    fn gemm_crate_and_hand_kernels_agree() {
        // the comparison itself asserts equal results on every shape
        let r = super::gemm_vs_hand(37, 1);
        assert_eq!(r.len(), 4);
        assert!(r.iter().all(|(_, h, g)| *h > 0.0 && *g > 0.0));
    }
}
