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

/// Rows ahead of the current one whose parameters and moments are prefetched.
const PREFETCH_AHEAD: usize = 8;

/// Sparse update over rows of `W` values: listed row `rows[i]` updates `params[r*W..(r+1)*W]`
/// (and its moments) from the gradient `grads[i]`. `step` must already count this update.
///
/// Returns whether an updated value is non-finite or beyond [`crate::math::VALUE_ABS_MAX`] (the
/// divergence guard, checked while the values are in registers: a second pass over the rows
/// cost a quarter of the update).
#[allow(clippy::too_many_arguments)]
#[must_use]
pub fn update_rows_compact<const W: usize>(hp: &AdamParams, lr: f32, step: u64, rows: &[u32], grads: &[[f32; W]], params: &mut [f32], m: &mut [f32], v: &mut [f32]) -> bool {
    let mut out_of_range = false;
    let t = step.max(1) as i32;
    let (a, c2) = (lr / (1.0 - hp.beta1.powi(t)), 1.0 / (1.0 - hp.beta2.powi(t)));
    let (pr, mr, vr) = (params.as_chunks_mut::<W>().0, m.as_chunks_mut::<W>().0, v.as_chunks_mut::<W>().0);
    for (i, (&r, g)) in rows.iter().zip(grads).enumerate() {
        // the rows are scattered: fetch the ones a few iterations ahead while this one computes
        if let Some(&ahead) = rows.get(i + PREFETCH_AHEAD) {
            let a = ahead as usize;
            if a < pr.len() {
                crate::prefetch::prefetch(pr[a].as_ptr());
                crate::prefetch::prefetch(mr[a].as_ptr());
                crate::prefetch::prefetch(vr[a].as_ptr());
            }
        }
        let r = r as usize;
        let (p, m, v) = (&mut pr[r], &mut mr[r], &mut vr[r]);
        let mut bad = false;
        for i in 0..W {
            m[i] = hp.beta1 * m[i] + (1.0 - hp.beta1) * g[i];
            v[i] = hp.beta2 * v[i] + (1.0 - hp.beta2) * g[i] * g[i];
            p[i] -= a * m[i] / ((v[i] * c2).sqrt() + hp.eps);
            // (NaN fails the comparison)
            bad |= !(p[i].abs() <= crate::math::VALUE_ABS_MAX);
        }
        out_of_range |= bad;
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
        let (mut m, mut v) = (vec![0.0; 6], vec![0.0; 6]);
        assert!(!update_rows_compact::<2>(&hp, 0.5, 1, &[2, 1], &[[-1.0, -1.0], [1.0, 1.0]], &mut p, &mut m, &mut v));
        assert!(p[0] == 0.0 && (p[2] + 0.5).abs() < 1e-5 && (p[4] - 0.5).abs() < 1e-5);
        // the same as the dense update on those rows
        let mut s = AdamState::new(2);
        let mut q = vec![0.0; 2];
        s.update_dense(&hp, 0.5, &mut q, &[-1.0, -1.0]);
        assert_eq!(&p[4..6], &q[..]);
        // a value pushed past the range, and a NaN gradient, are reported
        let mut big = vec![crate::math::VALUE_ABS_MAX; 2];
        let (mut m, mut v) = (vec![0.0; 2], vec![0.0; 2]);
        assert!(update_rows_compact::<2>(&hp, 0.5, 2, &[0], &[[-1.0, 0.0]], &mut big, &mut m, &mut v));
        let mut p = vec![0.0; 2];
        assert!(update_rows_compact::<2>(&hp, 0.5, 3, &[0], &[[f32::NAN, 0.0]], &mut p, &mut m, &mut v));
    }
}
