//! Adam (Kingma & Ba): dense for the renderer, lazy-sparse for volumes (only the vertices a batch
//! touched are updated; bias correction uses the global step, as in LazyAdam).
//!
//! `m <- b1 m + (1-b1) g`, `v <- b2 v + (1-b2) g^2`, `p <- p - lr * (m / (1-b1^t)) / (sqrt(v / (1-b2^t)) + eps)`.

pub use crate::math::adam::AdamParams;

/// First and second moments for a flat parameter buffer.
#[derive(Clone, Debug, PartialEq)]
pub struct AdamState {
    pub m: Vec<f32>,
    pub v: Vec<f32>,
    pub step: u64,
}

impl AdamState {
    pub fn new(n: usize) -> Self {
        Self { m: vec![0.0; n], v: vec![0.0; n], step: 0 }
    }

    /// Bias-correction factors for the current step: `(lr / (1-b1^t), 1 / (1-b2^t))`.
    fn corrections(&self, hp: &AdamParams, lr: f32) -> (f32, f32) {
        let t = self.step.max(1) as i32;
        (lr / (1.0 - hp.beta1.powi(t)), 1.0 / (1.0 - hp.beta2.powi(t)))
    }

    /// Dense update of every parameter.
    pub fn update_dense(&mut self, hp: &AdamParams, lr: f32, params: &mut [f32], grad: &[f32]) {
        self.step += 1;
        let (a, c2) = self.corrections(hp, lr);
        for i in 0..params.len() {
            adam_one(hp, a, c2, &mut params[i], &mut self.m[i], &mut self.v[i], grad[i]);
        }
    }
}

/// One Adam update of one value.
#[inline(always)]
pub fn adam_one(hp: &AdamParams, lr_c1: f32, c2: f32, p: &mut f32, m: &mut f32, v: &mut f32, g: f32) {
    *m = hp.beta1 * *m + (1.0 - hp.beta1) * g;
    *v = hp.beta2 * *v + (1.0 - hp.beta2) * g * g;
    *p -= lr_c1 * *m / ((*v * c2).sqrt() + hp.eps);
}

/// Adam's two moments of one row of `W` parameters, side by side: `m` then `v`. 128-byte aligned,
/// so for `W = 16` a row's moments fill one aligned pair of cache lines, which the sparse update
/// fetches together (the hardware's adjacent-line prefetch), where separate `m` and `v` arrays put
/// them in two scattered lines (session 22: Adam 1.2-1.4 -> 0.75-0.97 ms per 128^3 spheres step,
/// same values). Rows of fewer than 16 floats are padded to the 128 bytes.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(128))]
pub struct MomentRow<const W: usize> {
    pub m: [f32; W],
    pub v: [f32; W],
}

impl<const W: usize> Default for MomentRow<W> {
    fn default() -> Self {
        Self { m: [0.0; W], v: [0.0; W] }
    }
}

/// Adam's state for a buffer of rows of `W` parameters (a volume's features, one row per stored
/// vertex): the moments row by row, and the global step (LazyAdam's bias correction).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct RowMoments<const W: usize> {
    pub rows: Vec<MomentRow<W>>,
    pub step: u64,
}

impl<const W: usize> RowMoments<W> {
    /// Zero moments for `values` parameters (a whole number of rows).
    pub fn new(values: usize) -> Self {
        assert!(values.is_multiple_of(W), "{values} values are not rows of {W}");
        Self { rows: vec![MomentRow::default(); values / W], step: 0 }
    }

    /// From the flat `m` and `v` arrays (`rows * W` each, row-major), as files and devices hold them.
    pub fn from_split(m: &[f32], v: &[f32], step: u64) -> Self {
        assert!(m.len() == v.len() && m.len().is_multiple_of(W), "moments of {} and {} values are not rows of {W}", m.len(), v.len());
        let rows = m.chunks_exact(W).zip(v.chunks_exact(W)).map(|(m, v)| MomentRow { m: m.try_into().unwrap(), v: v.try_into().unwrap() }).collect();
        Self { rows, step }
    }

    /// The flat `m` and `v` arrays ([`RowMoments::from_split`]'s inverse).
    pub fn split(&self) -> (Vec<f32>, Vec<f32>) {
        (self.rows.iter().flat_map(|r| r.m).collect(), self.rows.iter().flat_map(|r| r.v).collect())
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.rows.len() * std::mem::size_of::<MomentRow<W>>()
    }

    /// Whether every moment is finite.
    pub fn is_finite(&self) -> bool {
        self.rows.iter().all(|r| r.m.iter().chain(&r.v).all(|x| x.is_finite()))
    }
}

/// Sparse update over rows of `W` values: listed row `rows[i]` updates `params[r*W..(r+1)*W]`
/// and its moments `moments[r]` from the gradient `grads[i]`. `step` must already count this update.
///
/// Returns whether an updated value is non-finite or beyond [`crate::math::VALUE_ABS_MAX`] (the
/// divergence guard, checked while the values are in registers: a second pass over the rows
/// cost a quarter of the update).
#[must_use]
pub fn update_rows_compact<const W: usize>(hp: &AdamParams, lr: f32, step: u64, rows: &[u32], grads: &[[f32; W]], params: &mut [f32], moments: &mut [MomentRow<W>]) -> bool {
    update_rows_with::<W>(hp, lr, step, rows, grads, params, moments, |_| {}, |_, _, _| {})
}

/// [`update_rows_compact`] with hooks per row, in the same pass: `ahead_of(r)` for the row
/// [`crate::prefetch::RECORDS_AHEAD`] ahead (to prefetch the caller's own state of it), and `each(r, before, row)`
/// around its update (`before` true just before it, false just after, `row` its values), so state
/// kept beside the values (a running average) is updated while the row is in the cache.
#[must_use]
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn update_rows_with<const W: usize>(hp: &AdamParams, lr: f32, step: u64, rows: &[u32], grads: &[[f32; W]], params: &mut [f32], moments: &mut [MomentRow<W>], mut ahead_of: impl FnMut(usize), mut each: impl FnMut(usize, bool, &[f32; W])) -> bool {
    let mut out_of_range = false;
    let t = step.max(1) as i32;
    let (a, c2) = (lr / (1.0 - hp.beta1.powi(t)), 1.0 / (1.0 - hp.beta2.powi(t)));
    let pr = params.as_chunks_mut::<W>().0;
    for (i, (&r, g)) in rows.iter().zip(grads).enumerate() {
        // the rows are scattered: fetch the ones a few iterations ahead while this one computes
        if let Some(&ahead) = rows.get(i + crate::prefetch::RECORDS_AHEAD) {
            let a = ahead as usize;
            if a < pr.len() && a < moments.len() {
                crate::prefetch::prefetch(pr[a].as_ptr());
                crate::prefetch::prefetch(moments[a].m.as_ptr());
                crate::prefetch::prefetch(moments[a].v.as_ptr());
                ahead_of(a);
            }
        }
        let r = r as usize;
        each(r, true, &pr[r]);
        let (p, mv) = (&mut pr[r], &mut moments[r]);
        let mut bad = false;
        for i in 0..W {
            mv.m[i] = hp.beta1 * mv.m[i] + (1.0 - hp.beta1) * g[i];
            mv.v[i] = hp.beta2 * mv.v[i] + (1.0 - hp.beta2) * g[i] * g[i];
            p[i] -= a * mv.m[i] / ((mv.v[i] * c2).sqrt() + hp.eps);
            // (NaN fails the comparison)
            bad |= !(p[i].abs() <= crate::math::VALUE_ABS_MAX);
        }
        out_of_range |= bad;
        each(r, false, &pr[r]);
    }
    out_of_range
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_moves_by_lr_against_the_gradient_sign() {
        let hp = AdamParams::default();
        let mut s = AdamState::new(3);
        let mut p = vec![1.0, 1.0, 1.0];
        s.update_dense(&hp, 0.1, &mut p, &[2.0, -0.001, 0.0]);
        assert!((p[0] - 0.9).abs() < 1e-6 && (p[1] - 1.1).abs() < 1e-5 && p[2] == 1.0);
    }

    #[test]
    fn sparse_rows_update_only_listed_rows_with_their_gradients() {
        let hp = AdamParams::default();
        let mut p = vec![0.0; 6];
        let mut mv = RowMoments::<2>::new(6);
        assert!(!update_rows_compact::<2>(&hp, 0.5, 1, &[2, 1], &[[-1.0, -1.0], [1.0, 1.0]], &mut p, &mut mv.rows));
        assert!(p[0] == 0.0 && (p[2] + 0.5).abs() < 1e-5 && (p[4] - 0.5).abs() < 1e-5);
        // the same as the dense update on those rows
        let mut s = AdamState::new(2);
        let mut q = vec![0.0; 2];
        s.update_dense(&hp, 0.5, &mut q, &[-1.0, -1.0]);
        assert_eq!(&p[4..6], &q[..]);
        // the same moments as the dense update, and the flat arrays round-trip
        let (m, v) = mv.split();
        assert_eq!((&m[4..6], &v[4..6]), (&s.m[..], &s.v[..]));
        assert!(m[..2].iter().chain(&v[..2]).all(|&x| x == 0.0), "an untouched row keeps zero moments");
        assert_eq!(RowMoments::<2>::from_split(&m, &v, 1), RowMoments { rows: mv.rows.clone(), step: 1 });
        // a value pushed past the range, and a NaN gradient, are reported
        let mut big = vec![crate::math::VALUE_ABS_MAX; 2];
        let mut mv = RowMoments::<2>::new(2);
        assert!(update_rows_compact::<2>(&hp, 0.5, 2, &[0], &[[-1.0, 0.0]], &mut big, &mut mv.rows));
        let mut p = vec![0.0; 2];
        assert!(update_rows_compact::<2>(&hp, 0.5, 3, &[0], &[[f32::NAN, 0.0]], &mut p, &mut mv.rows));
    }
}
