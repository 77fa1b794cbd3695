//! Polyak averaging of a volume's values, lazily per row: at its `n`-th step the average moves as
//! `e <- d_n e + (1 - d_n) p`, with the warm-up decay `d_n = min(d, (1 + n) / (10 + n))` so a short
//! stage is not held at its first values. A row the step does not touch keeps its value `p`, so
//! over the steps `a + 1 ..= b` its average catches up in closed form, `e <- p + (d_{a+1} ... d_b)
//! (e - p)`; that is applied when the row is next touched, and to every row at the end
//! ([`VolumeEma::finish`]). The products come from a running sum of `ln d_n`, one entry per step.

use crate::renderer::FEATURES;

/// The warm-up decay of the `n`-th step (from 1) of an average of decay `d`.
pub fn warm_decay(d: f32, n: u64) -> f32 {
    d.min((1.0 + n as f32) / (10.0 + n as f32))
}

/// The running average of one volume (same layout as its `data`), the step each row was last
/// averaged at, and the steps' decays.
#[derive(Clone, Debug, PartialEq)]
pub struct VolumeEma {
    values: Vec<f32>,
    last: Vec<u32>,
    decay: f32,
    clock: EmaClock,
}

/// The steps of one average: `log_cum[j] = ln d_1 + ... + ln d_j` for the steps `start + 1 ..=
/// start + j`.
#[derive(Clone, Debug, PartialEq)]
pub struct EmaClock {
    start: u64,
    log_cum: Vec<f64>,
    /// For the step `t` last entered: `recent[k] = factor(t - 1 - k, t - 1)`, the catch-up factor
    /// of a row last averaged `k` steps before `t - 1` (most rows; the others compute theirs).
    recent: Vec<f32>,
}

/// Steps back that [`EmaClock::recent`] covers: rows are touched every few to few hundred steps.
const RECENT: usize = 1024;

impl EmaClock {
    /// [`EmaClock::factor`]`(a, b)` for `b` the step before the last one entered, from the table
    /// when `a` is recent.
    #[inline]
    fn catch_up_factor(&self, a: u64, b: u64) -> f32 {
        match b.checked_sub(a) {
            None => 1.0,
            Some(k) if (k as usize) < self.recent.len() => self.recent[k as usize],
            Some(_) => self.factor(a, b),
        }
    }

    /// `d_{a+1} ... d_b`, the factor of the steps `a + 1 ..= b` (1 when `b <= a`).
    #[inline]
    pub fn factor(&self, a: u64, b: u64) -> f32 {
        if b <= a {
            return 1.0;
        }
        (self.log_cum[(b - self.start) as usize] - self.log_cum[(a - self.start) as usize]).exp() as f32
    }
}

impl VolumeEma {
    /// The average of `data` as it is after `step` steps (every row equal to its value).
    pub fn new(data: &[f32], step: u64, decay: f32) -> Self {
        Self { values: data.to_vec(), last: vec![step as u32; data.len() / FEATURES], decay, clock: EmaClock { start: step, log_cum: vec![0.0], recent: vec![1.0] } }
    }

    /// Enter step `step` (the next after the last one entered): its decay joins the clock.
    pub fn advance(&mut self, step: u64) {
        let c = &mut self.clock;
        debug_assert_eq!(step, c.start + c.log_cum.len() as u64);
        let n = step - c.start;
        let d = warm_decay(self.decay, n) as f64;
        c.log_cum.push(c.log_cum.last().copied().unwrap_or(0.0) + d.ln());
        // the catch-up factors back from step - 1, one exp each here instead of one per touched row
        let j = c.log_cum.len() - 2;
        let recent = (0..=j.min(RECENT - 1)).map(|k| (c.log_cum[j] - c.log_cum[j - k]).exp() as f32);
        c.recent.clear();
        c.recent.extend(recent);
    }

    /// The clock beside the averages and the rows' last steps, to update them in place.
    pub fn parts_mut(&mut self) -> (&EmaClock, &mut [f32], &mut [u32]) {
        (&self.clock, &mut self.values, &mut self.last)
    }

    /// The average after `step` steps (the last entered), every row caught up: what the run keeps.
    pub fn finish(&self, data: &[f32], step: u64) -> Vec<f32> {
        let mut out = self.values.clone();
        for (r, (e, p)) in out.chunks_exact_mut(FEATURES).zip(data.chunks_exact(FEATURES)).enumerate() {
            pull_towards(e, p, self.clock.factor(self.last[r] as u64, step));
        }
        out
    }
}

/// One step of the average: `e <- d e + (1 - d) p`, element-wise.
#[inline]
pub fn blend_step(e: &mut [f32], p: &[f32], d: f32) {
    for (e, p) in e.iter_mut().zip(p) {
        *e = d * *e + (1.0 - d) * p;
    }
}

/// The catch-up over steps that left `p` unchanged: `e <- p + q (e - p)`, element-wise, with `q`
/// the steps' product of decays ([`EmaClock::factor`]).
#[inline]
fn pull_towards(e: &mut [f32], p: &[f32], q: f32) {
    for (e, p) in e.iter_mut().zip(p) {
        *e = p + q * (*e - p);
    }
}

/// Step `step`'s catch-up and average of one row, around its update ([`crate::train::adam::update_rows_with`]'s
/// `each`): before the update (`before`), catch the average up over the steps since the row was
/// last averaged (through step `step - 1`, `e <- p + q (e - p)`); after it, `e <- d e + (1 - d) p`
/// with the step's decay `d` ([`step_decay`]) and mark the row averaged at `step`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn around_update(clock: &EmaClock, step: u64, d: f32, r: usize, before: bool, row: &[f32], values: &mut [f32], last: &mut [u32]) {
    let e = &mut values[r * FEATURES..(r + 1) * FEATURES];
    if before {
        let q = clock.catch_up_factor(last[r] as u64, step - 1);
        if q != 1.0 {
            pull_towards(e, row, q);
        }
    } else {
        blend_step(e, row, d);
        last[r] = step as u32;
    }
}

/// The decay `d_n` of step `step`'s average.
pub fn step_decay(clock: &EmaClock, step: u64) -> f32 {
    clock.factor(step - 1, step)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lazy average equals the dense one (every row averaged every step, with the same
    /// warm-up decays) on a schedule of touches, and lags the values.
    #[test]
    fn lazy_average_matches_the_dense_one() {
        let rows = 5;
        let d = 0.95f32;
        let start = 7u64;
        let mut data: Vec<f32> = (0..rows * FEATURES).map(|i| (i as f32 * 0.37).sin()).collect();
        let mut lazy = VolumeEma::new(&data, start, d);
        let mut dense = data.clone();
        for step in start + 1..=start + 60 {
            lazy.advance(step);
            let touched: Vec<u32> = (0..rows as u32).filter(|r| (step * 7 + *r as u64 * 3) % 5 < 2).collect();
            let clock = lazy.clock.clone();
            let dn_step = step_decay(&clock, step);
            for &r in &touched {
                let r = r as usize;
                let row = data[r * FEATURES..(r + 1) * FEATURES].to_vec();
                around_update(&clock, step, dn_step, r, true, &row, &mut lazy.values, &mut lazy.last);
                for c in 0..FEATURES {
                    data[r * FEATURES + c] += ((step as f32) * 0.1 + c as f32).cos() * 0.05;
                }
                around_update(&clock, step, dn_step, r, false, &data[r * FEATURES..(r + 1) * FEATURES], &mut lazy.values, &mut lazy.last);
            }
            let dn = warm_decay(d, step - start);
            for (e, p) in dense.iter_mut().zip(&data) {
                *e = dn * *e + (1.0 - dn) * p;
            }
        }
        let got = lazy.finish(&data, start + 60);
        for (a, b) in got.iter().zip(&dense) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
        assert!(got.iter().zip(&data).any(|(a, b)| (a - b).abs() > 1e-3), "the average should lag the values");
        // the first step's warm-up decay is 2/11: the average is mostly the new value
        assert!((warm_decay(0.999, 1) - 2.0 / 11.0).abs() < 1e-6 && warm_decay(0.999, 1_000_000) == 0.999);
    }
}
