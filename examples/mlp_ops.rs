//! Dev probe: time of each dense op of the renderer MLP on one thread (N samples per batch).
use cnerf::renderer::kernels::*;
use std::time::Instant;

fn mk<const K: usize>(n: usize, s: f32) -> Vec<[f32; K]> {
    (0..n).map(|i| std::array::from_fn(|k| (((i * K + k) as f32) * s).sin())).collect()
}

fn time(label: &str, macs: usize, n: usize, reps: usize, mut f: impl FnMut()) {
    f();
    let t = Instant::now();
    for _ in 0..reps {
        f();
    }
    let s = t.elapsed().as_secs_f64();
    println!("{label:<28} {:7.1} ns/sample {:6.1} GFLOP/s", s * 1e9 / (reps * n) as f64, (2 * macs * n * reps) as f64 / s / 1e9);
}

#[inline(never)]
fn l4_rows8(a: &[[f32; 64]], bt: &[[f32; 64]], c: &mut [[f32; 3]]) {
    // 8 rows at once: per output, one 8-lane accumulator per row, then reduce
    for (ab, cb) in a.chunks(8).zip(c.chunks_mut(8)) {
        let mut acc = [[[0.0f32; 8]; 3]; 8];
        for (j, an) in ab.iter().enumerate() {
            for o in 0..3 {
                for k0 in (0..64).step_by(8) {
                    for l in 0..8 {
                        acc[j][o][l] = an[k0 + l].mul_add(bt[o][k0 + l], acc[j][o][l]);
                    }
                }
            }
        }
        for (j, cn) in cb.iter_mut().enumerate() {
            for o in 0..3 {
                let v = acc[j][o];
                let s4 = [v[0] + v[4], v[1] + v[5], v[2] + v[6], v[3] + v[7]];
                let s2 = [s4[0] + s4[2], s4[1] + s4[3]];
                cn[o] = s2[0] + s2[1];
            }
        }
    }
}

#[inline(never)]
fn l4_k_outer(a: &[[f32; 64]], w: &[[f32; 3]], c: &mut [[f32; 3]]) {
    // 16 rows at once, vectorised over rows: column gather of a is the cost
    for (ab, cb) in a.chunks_exact(16).zip(c.chunks_exact_mut(16)) {
        let mut acc = [[0.0f32; 16]; 3];
        for k in 0..64 {
            let col: [f32; 16] = std::array::from_fn(|j| ab[j][k]);
            for o in 0..3 {
                for j in 0..16 {
                    acc[o][j] = col[j].mul_add(w[k][o], acc[o][j]);
                }
            }
        }
        for j in 0..16 {
            cb[j] = [acc[0][j], acc[1][j], acc[2][j]];
        }
    }
}

fn main() {
    let n = 1024;
    let reps = 2000;
    let f16 = mk::<16>(n, 0.3);
    let h32 = mk::<32>(n, 0.2);
    let h64 = mk::<64>(n, 0.1);
    let d3 = mk::<3>(n, 0.7);
    let w16_32 = mk::<32>(16, 0.11);
    let w32_16 = mk::<16>(32, 0.13);
    let w16_64 = mk::<64>(16, 0.17);
    let w64_16 = mk::<16>(64, 0.19);
    let w3_64 = mk::<64>(3, 0.23);
    let w32_16t = mk::<16>(32, 0.29);
    let mut o32 = vec![[0.0f32; 32]; n];
    let mut o16 = vec![[0.0f32; 16]; n];
    let mut o64 = vec![[0.0f32; 64]; n];
    let mut o3 = vec![[0.0f32; 3]; n];
    for _ in 0..2 {
        time("fwd L1 16->32", 512, n, reps, || gemm_rows(std::hint::black_box(&f16), &w16_32, |_| [0.0; 32], &mut o32));
        let b32 = [0.1f32; 32];
        time("fwd L1 bias", 512, n, reps, || gemm_rows(std::hint::black_box(&f16), &w16_32, |_| b32, &mut o32));
        time("fwd L1 relu", 512, n, reps, || gemm_rows_then(std::hint::black_box(&f16), &w16_32, |_| [0.0; 32], Relu, &mut o32));
        time("fwd L1 bias+relu", 512, n, reps, || gemm_rows_then(std::hint::black_box(&f16), &w16_32, |_| b32, Relu, &mut o32));
        time("fwd L2 32->16", 512, n, reps, || gemm_rows(std::hint::black_box(&h32), &w32_16, |_| [0.0; 16], &mut o16));
        time("fwd L3 16->64", 1024, n, reps, || gemm_rows(std::hint::black_box(&f16), &w16_64, |_| [0.0; 64], &mut o64));
        time("fwd L4 64->3 dot", 192, n, reps, || gemm_rows_dot(std::hint::black_box(&h64), &w3_64, |_| [0.0; 3], &mut o3));
        time("fwd L4 rows8", 192, n, reps, || l4_rows8(std::hint::black_box(&h64), &w3_64, &mut o3));
        let w64_3 = mk::<3>(64, 0.23);
        time("fwd L4 k-outer", 192, n, reps, || l4_k_outer(std::hint::black_box(&h64), &w64_3, &mut o3));
        time("bwd dh3 3->64", 192, n, reps, || gemm_rows(std::hint::black_box(&d3), &w3_64, |_| [0.0; 64], &mut o64));
        let h64r = mk::<64>(n, 0.31);
        time("bwd dh3 + relu' mask", 192, n, reps, || gemm_rows_then(std::hint::black_box(&d3), &w3_64, |_| [0.0; 64], ReluMask(&h64r), &mut o64));
        let h32r = mk::<32>(n, 0.37);
        time("bwd dh1 + relu' mask", 512, n, reps, || gemm_rows_then(std::hint::black_box(&f16), &w16_32, |_| [0.0; 32], ReluMask(&h32r), &mut o32));
        time("bwd dg 64->16", 1024, n, reps, || gemm_rows(std::hint::black_box(&h64), &w64_16, |_| [0.0; 16], &mut o16));
        time("bwd dh1 16->32", 512, n, reps, || gemm_rows(std::hint::black_box(&f16), &w16_32, |_| [0.0; 32], &mut o32));
        time("bwd dfeat 32->16", 512, n, reps, || gemm_rows(std::hint::black_box(&h32), &w32_16t, |_| [0.0; 16], &mut o16));
        let mut dw = vec![[0.0f32; 64]; 3];
        time("dW4t 3x64", 192, n, reps, || gemm_at_b_acc(std::hint::black_box(&d3), &h64, &mut dw));
        let mut dw = vec![[0.0f32; 64]; 16];
        time("dW3g 16x64", 1024, n, reps, || gemm_at_b_acc(std::hint::black_box(&f16), &h64, &mut dw));
        let mut dw = vec![[0.0f32; 16]; 32];
        time("dW2 32x16", 512, n, reps, || gemm_at_b_acc(std::hint::black_box(&h32), &f16, &mut dw));
        let mut dw = vec![[0.0f32; 32]; 16];
        time("dW1 16x32", 512, n, reps, || gemm_at_b_acc(std::hint::black_box(&f16), &h32, &mut dw));
        let mut dw = vec![[0.0f32; 32]; 16];
        time("dW1 wide", 512, n, reps, || gemm_at_b_acc_transposed(std::hint::black_box(&f16), &h32, &mut dw));
        let mut dw = vec![[0.0f32; 64]; 16];
        time("dW3g wide", 1024, n, reps, || gemm_at_b_acc_transposed(std::hint::black_box(&f16), &h64, &mut dw));
        let mut dw = vec![[0.0f32; 16]; 32];
        time("dW1^T via (dh1, feat) 32x16", 512, n, reps, || gemm_at_b_acc(std::hint::black_box(&h32), &f16, &mut dw));
        let mut dw = vec![[0.0f32; 16]; 64];
        time("dW3g^T via (dh3, g) 64x16", 1024, n, reps, || gemm_at_b_acc(std::hint::black_box(&h64), &f16, &mut dw));
        println!();
    }
}
