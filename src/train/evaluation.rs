//! Evaluation during a run: when it is due (every `eval_every_seconds`, at each of
//! `eval_at_seconds`, and at the end), the mean training loss since the last one, and the log of
//! test PSNR against training seconds, kept on disk as `log.csv` as it grows.

use super::backend::StepBackend;
use super::config::TrainConfig;
use super::progress::Progress;
use super::scene::SceneState;
use crate::metrics::{LogRow, RunLog};
use crate::renderer::mlp::Weights;
use anyhow::Context;
use std::path::PathBuf;

pub struct Evaluation {
    /// `eval_at_seconds` still ahead.
    marks: Vec<f64>,
    next: f64,
    every: f64,
    loss_sum: f64,
    loss_n: u64,
    /// The last PSNR measured (the last scene's), for the progress bar.
    pub last_psnr: f64,
    pub log: RunLog,
    csv: PathBuf,
}

impl Evaluation {
    /// From training second `seconds` on (a resumed run's), continuing `log`.
    pub fn new(cfg: &TrainConfig, seconds: f64, log: RunLog, csv: PathBuf) -> Self {
        let mut marks = cfg.eval_at_seconds.clone();
        marks.retain(|&t| t > seconds);
        let next = (seconds / cfg.eval_every_seconds).floor() * cfg.eval_every_seconds + cfg.eval_every_seconds;
        Self { marks, next, every: cfg.eval_every_seconds, loss_sum: 0.0, loss_n: 0, last_psnr: f64::NAN, log, csv }
    }

    /// A step's training MSE, for the mean logged at the next evaluation.
    pub fn record_loss(&mut self, mse: f64) {
        self.loss_sum += mse;
        self.loss_n += 1;
    }

    pub fn due(&self, secs: f64, budget_done: bool) -> bool {
        secs >= self.next || self.marks.first().is_some_and(|&t| secs >= t) || budget_done
    }

    /// Evaluate every scene, log a row each (and a line), write `log.csv`, and move to the next
    /// due time after `secs`.
    #[allow(clippy::too_many_arguments)]
    pub fn run(&mut self, secs: f64, step: u64, scenes: &[SceneState], backend: &dyn StepBackend, weights: &Weights<f32>, cfg: &TrainConfig, progress: &Progress) -> anyhow::Result<()> {
        let train_loss = if self.loss_n > 0 { self.loss_sum / self.loss_n as f64 } else { f64::NAN };
        for (idx, s) in scenes.iter().enumerate() {
            let p = backend.eval_psnr(idx, s, weights, cfg)?;
            self.last_psnr = p;
            self.log.rows.push(LogRow { seconds: secs, step, resolution: s.volume.res, train_loss, test_psnr: p, scene: s.name.clone() });
            progress.line(&format!("{:8.1} s  step {:6}  {:4}^3  loss {:.5}  test PSNR {:6.2} dB  [{}]", secs, step, s.volume.res, self.loss_sum / self.loss_n.max(1) as f64, p, s.name));
        }
        // keep the log on disk as it grows, so an interrupted run keeps its curve
        self.write_csv()?;
        self.loss_sum = 0.0;
        self.loss_n = 0;
        while self.next <= secs {
            self.next += self.every;
        }
        self.marks.retain(|&t| t > secs);
        Ok(())
    }

    pub fn write_csv(&self) -> anyhow::Result<()> {
        self.log.write_csv(&self.csv).with_context(|| format!("writing {}", self.csv.display()))
    }
}
