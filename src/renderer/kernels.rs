//! Dense-layer kernels on row-major batches with compile-time widths, written so the compiler keeps
//! a block of output rows in registers and vectorises over the output width.
//!
//! Shapes: a batch is `&[[T; K]]` (N rows of K). A weight matrix in *input-major* layout is
//! `&[[T; O]]` with K rows (`W^T`, so `y = x W^T` reads one contiguous row per input).

use crate::math::Real;

const ROWS: usize = 4;

/// What a kernel does to each output row while it is still in registers (an activation, or a
/// backward mask), saving a second pass over the output.
///
/// A trait with an always-inlined method rather than a closure: LLVM left closure epilogues as
/// calls, which keeps the accumulators in memory through the K loop (measured 2-3.5x slower).
pub trait Epilogue<T, const O: usize> {
    /// Transform output row `n` in place.
    fn apply(&self, n: usize, row: &mut [T; O]);
}

/// No epilogue.
pub struct Keep;

impl<T, const O: usize> Epilogue<T, O> for Keep {
    #[inline(always)]
    fn apply(&self, _: usize, _: &mut [T; O]) {}
}

/// `row = relu(row)`.
pub struct Relu;

impl<T: Real, const O: usize> Epilogue<T, O> for Relu {
    #[inline(always)]
    fn apply(&self, _: usize, row: &mut [T; O]) {
        for v in row.iter_mut() {
            *v = crate::math::activation::relu(*v);
        }
    }
}

/// `row *= relu'(h[n])`, with `h` the forward layer's (post-relu) output: the backward mask.
pub struct ReluMask<'a, T, const O: usize>(pub &'a [[T; O]]);

impl<T: Real, const O: usize> Epilogue<T, O> for ReluMask<'_, T, O> {
    #[inline(always)]
    fn apply(&self, n: usize, row: &mut [T; O]) {
        let h = &self.0[n];
        for o in 0..O {
            row[o] = row[o] * crate::math::activation::relu_grad_from_output(h[o]);
        }
    }
}

/// `c[n] = init(n) + sum_k a[n][k] * b[k]` for every row `n` (`a`: N x K, `b`: K x O, `c`: N x O).
/// `init(n)` gives the starting row (a bias, or zeros).
#[inline]
pub fn gemm_rows<T: Real, const K: usize, const O: usize>(a: &[[T; K]], b: &[[T; O]], init: impl Fn(usize) -> [T; O], c: &mut [[T; O]]) {
    gemm_rows_then(a, b, init, Keep, c);
}

/// [`gemm_rows`] with an [`Epilogue`] on each output row.
///
/// Rows go in blocks of `R` rows by a tile of `C` outputs whose `R x C` accumulators take 8 of
/// AVX2's 16 vector registers, leaving room for the tile of `b` and the broadcasts (a block of
/// 4 rows x 32 outputs, 16 accumulators, spilled: 16 -> 32 ran at 55 GFLOP/s, 16 -> 64 at 41):
/// up to 16 outputs 4 rows, else 2 rows by tiles of 32 outputs.
#[inline(never)]
pub fn gemm_rows_then<T: Real, const K: usize, const O: usize>(a: &[[T; K]], b: &[[T; O]], init: impl Fn(usize) -> [T; O], post: impl Epilogue<T, O>, c: &mut [[T; O]]) {
    if O > 16 && O.is_multiple_of(32) {
        gemm_row_blocks::<T, K, O, 2, 32>(a, b, init, post, c)
    } else if O > 16 && O.is_multiple_of(16) {
        gemm_row_blocks::<T, K, O, 2, 16>(a, b, init, post, c)
    } else {
        gemm_row_blocks::<T, K, O, ROWS, O>(a, b, init, post, c)
    }
}

/// [`gemm_rows_then`] with `R` (1 to 4) rows per block and tiles of `C` outputs (`C` divides `O`).
#[inline(always)]
fn gemm_row_blocks<T: Real, const K: usize, const O: usize, const R: usize, const C: usize>(a: &[[T; K]], b: &[[T; O]], init: impl Fn(usize) -> [T; O], post: impl Epilogue<T, O>, c: &mut [[T; O]]) {
    debug_assert_eq!(b.len(), K);
    debug_assert_eq!(a.len(), c.len());
    // (a runtime check: the branches of `gemm_rows_then` not taken for an `O` instantiate it too)
    debug_assert!(R >= 1 && R <= 4 && C >= 1 && O.is_multiple_of(C));
    let n = a.len();
    let full = n / R * R;
    let mut r = 0;
    while r < full {
        if O > C && K > 4 {
            // several tiles over a long enough sum: accumulate in the output rows themselves
            // (through a local copy of the rows, 16 -> 64 ran at 23 against 32 GFLOP/s single
            // thread; 3 -> 64, with little work per tile, ran at 16 through the copy, 11-14 in place)
            row_block_in_place::<T, K, O, R, C>(&a[r..r + R], b, r, &init, &post, (&mut c[r..r + R]).try_into().unwrap());
            r += R;
            continue;
        }
        // one tile: a local block (in place, or through `row_block_in_place`, 16 -> 32 lost a
        // sixth: 36 against 30 GFLOP/s)
        let mut rows = [[T::zero(); O]; R];
        for (j, row) in rows.iter_mut().enumerate() {
            *row = init(r + j);
        }
        for o0 in (0..O).step_by(C) {
            // (`std::array::from_fn` here was left as a call)
            let mut acc = [[T::zero(); C]; R];
            for (j, accj) in acc.iter_mut().enumerate() {
                accj.copy_from_slice(&rows[j][o0..o0 + C]);
            }
            for k in 0..K {
                let bk: &[T; C] = b[k][o0..o0 + C].try_into().unwrap();
                for (j, accj) in acc.iter_mut().enumerate() {
                    let s = a[r + j][k];
                    for o in 0..C {
                        accj[o] = s.mul_add(bk[o], accj[o]);
                    }
                }
            }
            for (j, accj) in acc.iter().enumerate() {
                rows[j][o0..o0 + C].copy_from_slice(accj);
            }
        }
        // the epilogue row by row, written out: as a loop over the rows, LLVM vectorises it
        // across rows with gathers and scatters (measured 3.5x slower for the whole kernel)
        post.apply(r, &mut rows[0]);
        if R > 1 {
            post.apply(r + 1, &mut rows[1]);
        }
        if R > 2 {
            post.apply(r + 2, &mut rows[2]);
        }
        if R > 3 {
            post.apply(r + 3, &mut rows[3]);
        }
        c[r..r + R].copy_from_slice(&rows);
        r += R;
    }
    for r in full..n {
        let mut acc = init(r);
        for k in 0..K {
            let s = a[r][k];
            for o in 0..O {
                acc[o] = s.mul_add(b[k][o], acc[o]);
            }
        }
        post.apply(r, &mut acc);
        c[r] = acc;
    }
}

/// One block of [`gemm_row_blocks`] written into the output: `rows` (the block's `R` rows of
/// `c`) become `post(init + a b)` for `a` the block's `R` rows of the input.
#[inline(always)]
fn row_block_in_place<T: Real, const K: usize, const O: usize, const R: usize, const C: usize>(a: &[[T; K]], b: &[[T; O]], r: usize, init: &impl Fn(usize) -> [T; O], post: &impl Epilogue<T, O>, rows: &mut [[T; O]; R]) {
    for (j, row) in rows.iter_mut().enumerate() {
        *row = init(r + j);
    }
    for o0 in (0..O).step_by(C) {
        let mut acc = [[T::zero(); C]; R];
        for (j, accj) in acc.iter_mut().enumerate() {
            accj.copy_from_slice(&rows[j][o0..o0 + C]);
        }
        for k in 0..K {
            let bk: &[T; C] = b[k][o0..o0 + C].try_into().unwrap();
            for (j, accj) in acc.iter_mut().enumerate() {
                let s = a[j][k];
                for o in 0..C {
                    accj[o] = s.mul_add(bk[o], accj[o]);
                }
            }
        }
        for (j, accj) in acc.iter().enumerate() {
            rows[j][o0..o0 + C].copy_from_slice(accj);
        }
    }
    // written out, as in `gemm_row_blocks` (a loop over the rows is vectorised across them)
    post.apply(r, &mut rows[0]);
    if R > 1 {
        post.apply(r + 1, &mut rows[1]);
    }
    if R > 2 {
        post.apply(r + 2, &mut rows[2]);
    }
    if R > 3 {
        post.apply(r + 3, &mut rows[3]);
    }
}

/// Lanes of the dot-product kernel's partial sums (one AVX2 register of f32).
const LANES: usize = 8;
/// Rows the dot-product kernel keeps in flight: 3 rows x 3 outputs hold 9 accumulators of
/// [`LANES`] (8 rows held 24 and spilled: 64 -> 3 ran at 25 GFLOP/s, 3 rows at 37).
const DOT_ROWS: usize = 3;

/// `c[n][o] = init(n)[o] + <a[n], bt[o]>` for every row `n`, with `bt` the weight matrix in
/// *output-major* layout (O rows of K): the form for narrow outputs (O = 3), where [`gemm_rows`]
/// cannot vectorise over the output width. Each dot product keeps [`LANES`] partial sums, summed
/// pairwise at the end; [`DOT_ROWS`] rows run interleaved so the sums' latencies overlap.
#[inline(never)]
pub fn gemm_rows_dot<T: Real, const K: usize, const O: usize>(a: &[[T; K]], bt: &[[T; K]], init: impl Fn(usize) -> [T; O], c: &mut [[T; O]]) {
    debug_assert_eq!(bt.len(), O);
    debug_assert_eq!(a.len(), c.len());
    let kfull = K / LANES * LANES;
    for (blk, (ab, cb)) in a.chunks(DOT_ROWS).zip(c.chunks_mut(DOT_ROWS)).enumerate() {
        let mut acc = [[[T::zero(); LANES]; O]; DOT_ROWS];
        for (j, an) in ab.iter().enumerate() {
            for o in 0..O {
                for k0 in (0..kfull).step_by(LANES) {
                    for l in 0..LANES {
                        acc[j][o][l] = an[k0 + l].mul_add(bt[o][k0 + l], acc[j][o][l]);
                    }
                }
            }
        }
        for (j, (an, cn)) in ab.iter().zip(cb.iter_mut()).enumerate() {
            let mut out = init(blk * DOT_ROWS + j);
            for o in 0..O {
                let v = acc[j][o];
                let s4 = [v[0] + v[4], v[1] + v[5], v[2] + v[6], v[3] + v[7]];
                let mut s = (s4[0] + s4[2]) + (s4[1] + s4[3]);
                for k in kfull..K {
                    s = an[k].mul_add(bt[o][k], s);
                }
                out[o] = out[o] + s;
            }
            *cn = out;
        }
    }
}

/// `dw[k][o] += sum_n x[n][k] * dy[n][o]` for an output that is wide (O > 16) or narrow (O = 3),
/// computed as its transpose `dy^T x` (O x K) and added back. [`gemm_at_b_acc`] keeps `4 x O`
/// accumulators in registers, which spill for wide O (measured 13x slower for 16 x 32) and do not
/// vectorise for narrow O; the transpose puts K or a register-sized width on the vector axis.
#[inline]
pub fn gemm_at_b_acc_transposed<T: Real, const K: usize, const O: usize>(x: &[[T; K]], dy: &[[T; O]], dw: &mut [[T; O]]) {
    debug_assert_eq!(dw.len(), K);
    let mut t = [[T::zero(); K]; O];
    gemm_at_b_acc(dy, x, &mut t);
    for (k, row) in dw.iter_mut().enumerate() {
        for o in 0..O {
            row[o] = row[o] + t[o][k];
        }
    }
}

/// `dw[k] += sum_n x[n][k] * dy[n]` (weight gradient in input-major layout: `x`: N x K, `dy`: N x O).
#[inline(never)]
pub fn gemm_at_b_acc<T: Real, const K: usize, const O: usize>(x: &[[T; K]], dy: &[[T; O]], dw: &mut [[T; O]]) {
    debug_assert_eq!(dw.len(), K);
    debug_assert_eq!(x.len(), dy.len());
    let kfull = K / ROWS * ROWS;
    let mut k0 = 0;
    while k0 < kfull {
        let mut acc = [dw[k0], dw[k0 + 1], dw[k0 + 2], dw[k0 + 3]];
        for (xn, dyn_) in x.iter().zip(dy) {
            for (j, accj) in acc.iter_mut().enumerate() {
                let s = xn[k0 + j];
                for o in 0..O {
                    accj[o] = s.mul_add(dyn_[o], accj[o]);
                }
            }
        }
        dw[k0..k0 + ROWS].copy_from_slice(&acc);
        k0 += ROWS;
    }
    for k in kfull..K {
        let mut acc = dw[k];
        for (xn, dyn_) in x.iter().zip(dy) {
            let s = xn[k];
            for o in 0..O {
                acc[o] = s.mul_add(dyn_[o], acc[o]);
            }
        }
        dw[k] = acc;
    }
}

/// Transpose a K x O matrix into O x K.
pub fn transpose<T: Real, const K: usize, const O: usize>(w: &[[T; O]], out: &mut [[T; K]]) {
    for k in 0..K {
        for o in 0..O {
            out[o][k] = w[k][o];
        }
    }
}

/// Column sums `db += sum_n dy[n]`.
#[inline]
pub fn col_sum_acc<T: Real, const O: usize>(dy: &[[T; O]], db: &mut [T; O]) {
    for row in dy {
        for o in 0..O {
            db[o] = db[o] + row[o];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: &[[f64; 5]], b: &[[f64; 7]]) -> Vec<[f64; 7]> {
        a.iter()
            .map(|r| {
                let mut o = [0.0; 7];
                for k in 0..5 {
                    for j in 0..7 {
                        o[j] += r[k] * b[k][j];
                    }
                }
                o
            })
            .collect()
    }

    /// `c = a b + init` against the plain triple loop, for an output width `O` and `n` rows.
    fn check_gemm_width<const K: usize, const O: usize>(n: usize) {
        let a: Vec<[f64; K]> = (0..n).map(|i| std::array::from_fn(|k| ((i * K + k) as f64 * 0.37).sin())).collect();
        let b: Vec<[f64; O]> = (0..K).map(|k| std::array::from_fn(|o| ((k * O + o) as f64 * 0.91).cos())).collect();
        let mut c = vec![[0.0; O]; n];
        gemm_rows_then(&a, &b, |i| [i as f64; O], Relu, &mut c);
        for i in 0..n {
            for o in 0..O {
                let s: f64 = i as f64 + (0..K).map(|k| a[i][k] * b[k][o]).sum::<f64>();
                assert!((c[i][o] - s.max(0.0)).abs() < 1e-12, "K={K} O={O} n={n} row {i} col {o}");
            }
        }
    }

    #[test]
    fn every_row_block_and_output_tile_matches_naive() {
        // 4-row blocks (O <= 16), 2 rows x 32-output tiles (O = 32, 64, 96), 2 rows x 16-output
        // tiles (O = 48), each with a partial block of rows at the end
        for n in [1, 2, 3, 5, 9] {
            check_gemm_width::<3, 16>(n);
            check_gemm_width::<16, 32>(n);
            check_gemm_width::<16, 64>(n);
            check_gemm_width::<5, 96>(n);
            check_gemm_width::<7, 48>(n);
            check_gemm_width::<3, 64>(n);
        }
    }

    #[test]
    fn kernels_match_naive() {
        let a: Vec<[f64; 5]> = (0..11).map(|n| std::array::from_fn(|k| ((n * 5 + k) as f64 * 0.37).sin())).collect();
        let b: Vec<[f64; 7]> = (0..5).map(|k| std::array::from_fn(|j| ((k * 7 + j) as f64 * 0.91).cos())).collect();
        let mut c = vec![[0.0; 7]; 11];
        gemm_rows(&a, &b, |_| [0.5; 7], &mut c);
        let want = naive(&a, &b);
        for (x, y) in c.iter().zip(&want) {
            for j in 0..7 {
                assert!((x[j] - y[j] - 0.5).abs() < 1e-12);
            }
        }
        // dw = a^T c
        let mut dw = vec![[1.0; 7]; 5];
        gemm_at_b_acc(&a, &c, &mut dw);
        let mut dw2 = vec![[1.0; 7]; 5];
        gemm_at_b_acc_transposed(&a, &c, &mut dw2);
        for k in 0..5 {
            for j in 0..7 {
                let s: f64 = (0..11).map(|n| a[n][k] * c[n][j]).sum();
                assert!((dw[k][j] - 1.0 - s).abs() < 1e-12);
                assert!((dw2[k][j] - 1.0 - s).abs() < 1e-12);
            }
        }
        let mut t = vec![[0.0; 5]; 7];
        transpose::<f64, 5, 7>(&b, &mut t);
        assert_eq!(t[3][2], b[2][3]);
        // the dot form (output-major weights) on a width with a lane remainder (K = 37) and a
        // partial block of rows (19)
        let a: Vec<[f64; 37]> = (0..19).map(|n| std::array::from_fn(|k| ((n * 37 + k) as f64 * 0.21).sin())).collect();
        let bt: Vec<[f64; 37]> = (0..3).map(|o| std::array::from_fn(|k| ((o * 37 + k) as f64 * 0.53).cos())).collect();
        let mut c = vec![[0.0; 3]; 19];
        gemm_rows_dot(&a, &bt, |n| [n as f64; 3], &mut c);
        for n in 0..19 {
            for o in 0..3 {
                let s: f64 = (0..37).map(|k| a[n][k] * bt[o][k]).sum();
                assert!((c[n][o] - n as f64 - s).abs() < 1e-12);
            }
        }
    }
}

