//! The schedule: coarse-to-fine stages, the learning-rate decay, occupancy refreshes and the rounds
//! in which scenes take turns.

use super::config::{TrainConfig, Until};
use rand::Rng;
use serde::Serialize;

/// How much training a run gets.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum Budget {
    Seconds(f64),
    Steps(u64),
}

/// Which cells an occupancy refresh samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Refresh {
    /// Every cell, `passes` jittered samples each.
    All { passes: usize },
    /// One of `of` interleaved subsets of the cells (cells `index, index + of, ...`), one sample each.
    Part { of: usize, index: usize },
}

/// Where the run is in its stages (part of the checkpoint state).
#[derive(Clone, Copy, Debug)]
pub struct StagePosition {
    pub stage: usize,
    pub start_step: u64,
    pub start_seconds: f64,
}

pub struct Schedule<'a> {
    pub cfg: &'a TrainConfig,
    pub budget: Budget,
}

impl Schedule<'_> {
    /// Whether the budget is spent at `step` / `secs`.
    pub fn budget_done(&self, step: u64, secs: f64) -> bool {
        match self.budget {
            Budget::Seconds(b) => secs >= b,
            Budget::Steps(b) => step >= b,
        }
    }

    /// Fraction of the budget spent (may pass 1 at the end).
    pub fn progress(&self, step: u64, secs: f64) -> f64 {
        match self.budget {
            Budget::Seconds(b) => secs / b,
            Budget::Steps(b) => step as f64 / b as f64,
        }
    }

    /// The learning-rate factor `f(step) ^ progress`, from 1 to the final factor
    /// `f(step) = lr_final_factor * min(1, lr_final_steps / step)`: runs of up to `lr_final_steps`
    /// steps end at `lr_final_factor`, longer ones lower, in proportion to their steps (a fast machine
    /// or a long budget takes many more steps at each rate, and over-fits the training views).
    pub fn lr_decay(&self, step: u64, secs: f64) -> f32 {
        let mut last = self.cfg.lr_final_factor;
        if let Some(n) = self.cfg.lr_final_steps {
            if step > n {
                last *= (n as f64 / step as f64) as f32;
            }
        }
        last.powf(self.progress(step, secs).clamp(0.0, 1.0) as f32)
    }

    /// Whether stage `at.stage` is over. `Steps` / `Seconds` count from the stage's start; `Share`
    /// stages end at their cumulative share of the budget from the start of the run (so a resumed
    /// run with a new budget keeps a consistent schedule). The last stage runs until the budget is
    /// spent.
    pub fn stage_over(&self, at: &StagePosition, step: u64, secs: f64) -> bool {
        let stages = &self.cfg.stages;
        let share = |s: &super::config::Stage| if let Until::Share(f) = s.until { f } else { 0.0 };
        let total_share: f64 = stages.iter().map(share).sum();
        let cum_share: f64 = stages[..=at.stage].iter().map(share).sum();
        match stages[at.stage].until {
            Until::Steps(n) => step - at.start_step >= n,
            Until::Seconds(s) => secs - at.start_seconds >= s,
            Until::Share(_) if at.stage + 1 == stages.len() => false,
            Until::Share(_) => match self.budget {
                Budget::Seconds(b) => secs >= b * cum_share / total_share,
                Budget::Steps(b) => step as f64 >= b as f64 * cum_share / total_share,
            },
        }
    }

    /// The occupancy refresh due before step `step`, if any: every `occupancy_every` steps after
    /// the warm-up, the whole grid the first time, then a quarter of the cells (interleaved, so
    /// each cell every 4 refreshes).
    pub fn occupancy_refresh(&self, step: u64) -> Option<Refresh> {
        let cfg = self.cfg;
        if step < cfg.occupancy_warmup || !(step - cfg.occupancy_warmup).is_multiple_of(cfg.occupancy_every) {
            return None;
        }
        match (step - cfg.occupancy_warmup) / cfg.occupancy_every {
            0 => Some(Refresh::All { passes: 1 }),
            n => Some(Refresh::Part { of: 4, index: (n % 4) as usize }),
        }
    }
}

/// Which scene trains: rounds of `steps_per_round` steps on one scene drawn at random.
pub struct SceneRounds {
    per_round: u64,
    current: usize,
    left: u64,
}

impl SceneRounds {
    pub fn new(per_round: u64) -> Self {
        Self { per_round, current: 0, left: 0 }
    }

    /// The scene of the next step, out of `scenes` (a new round draws from `rng`, if more than one).
    pub fn next(&mut self, rng: &mut impl Rng, scenes: usize) -> usize {
        if self.left == 0 {
            self.current = if scenes > 1 { rng.random_range(0..scenes) } else { 0 };
            self.left = self.per_round;
        }
        self.left -= 1;
        self.current
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::config::Stage;

    fn cfg() -> TrainConfig {
        TrainConfig {
            stages: vec![Stage::new(16, Until::Share(1.0)), Stage::new(32, Until::Steps(5)), Stage::new(64, Until::Share(3.0))],
            ..Default::default()
        }
    }

    #[test]
    fn shares_count_from_the_run_start_and_steps_from_the_stage() {
        let c = cfg();
        let s = Schedule { cfg: &c, budget: Budget::Steps(100) };
        let at = |stage, start_step| StagePosition { stage, start_step, start_seconds: 0.0 };
        // shares: stage 0 ends at 1 / 4 of the budget
        assert!(!s.stage_over(&at(0, 0), 24, 0.0));
        assert!(s.stage_over(&at(0, 0), 25, 0.0));
        // steps from the stage's start
        assert!(!s.stage_over(&at(1, 25), 29, 0.0));
        assert!(s.stage_over(&at(1, 25), 30, 0.0));
        // the last stage never ends by itself
        assert!(!s.stage_over(&at(2, 30), 10_000, 0.0));
        let t = Schedule { cfg: &c, budget: Budget::Seconds(40.0) };
        assert!(t.stage_over(&at(0, 0), 0, 10.0) && !t.stage_over(&at(0, 0), 0, 9.9));
    }

    #[test]
    fn decay_runs_from_one_to_the_final_factor() {
        let c = TrainConfig { lr_final_factor: 0.1, ..Default::default() };
        let s = Schedule { cfg: &c, budget: Budget::Steps(10) };
        assert_eq!(s.lr_decay(0, 0.0), 1.0);
        assert!((s.lr_decay(5, 0.0) - 0.1f32.sqrt()).abs() < 1e-6);
        assert!((s.lr_decay(20, 0.0) - 0.1).abs() < 1e-7);
    }

    #[test]
    fn long_runs_end_at_a_final_factor_in_proportion_to_their_steps() {
        let c = TrainConfig { lr_final_factor: 0.1, lr_final_steps: Some(1000), ..Default::default() };
        // up to lr_final_steps steps: the plain decay
        let s = Schedule { cfg: &c, budget: Budget::Steps(1000) };
        assert!((s.lr_decay(500, 0.0) - 0.1f32.sqrt()).abs() < 1e-6);
        assert!((s.lr_decay(1000, 0.0) - 0.1).abs() < 1e-7);
        // four times the steps: a quarter of the final factor at the end, the same halfway in steps
        let s = Schedule { cfg: &c, budget: Budget::Steps(4000) };
        assert!((s.lr_decay(4000, 0.0) - 0.025).abs() < 1e-7);
        assert!((s.lr_decay(2000, 0.0) - 0.05f32.sqrt()).abs() < 1e-6);
        // a seconds budget counts the steps taken
        let s = Schedule { cfg: &c, budget: Budget::Seconds(10.0) };
        assert!((s.lr_decay(3000, 10.0) - 0.1 / 3.0).abs() < 1e-7);
        assert!((s.lr_decay(900, 10.0) - 0.1).abs() < 1e-7);
    }

    #[test]
    fn refreshes_start_whole_then_cycle_quarters() {
        let c = TrainConfig { occupancy_warmup: 10, occupancy_every: 4, ..Default::default() };
        let s = Schedule { cfg: &c, budget: Budget::Steps(100) };
        let got: Vec<_> = (0..30).filter_map(|k| s.occupancy_refresh(k).map(|r| (k, r))).collect();
        assert_eq!(got[0], (10, Refresh::All { passes: 1 }));
        assert_eq!(got[1..].iter().map(|&(k, r)| (k, r)).collect::<Vec<_>>(), [14, 18, 22, 26].iter().zip([1, 2, 3, 0]).map(|(&k, i)| (k, Refresh::Part { of: 4, index: i })).collect::<Vec<_>>());
    }

    #[test]
    fn rounds_keep_a_scene_for_steps_per_round() {
        use rand::SeedableRng;
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        let mut r = SceneRounds::new(3);
        let seq: Vec<usize> = (0..30).map(|_| r.next(&mut rng, 4)).collect();
        for c in seq.chunks(3) {
            assert!(c.iter().all(|&x| x == c[0]), "{seq:?}");
        }
        assert!(seq.iter().any(|&x| x != seq[0]), "several scenes drawn: {seq:?}");
    }
}
