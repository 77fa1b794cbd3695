//! The run's progress bar (hidden when not wanted, then lines go to stderr): position as the budget
//! spent, a message with the stage, loss, last test PSNR, steps/s and samples/s.

use indicatif::{ProgressBar, ProgressStyle};

pub struct Progress {
    bar: ProgressBar,
}

impl Progress {
    pub fn new(shown: bool) -> Self {
        let bar = if shown {
            let b = ProgressBar::new(1000);
            b.set_style(ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {msg}").expect("template").progress_chars("=> "));
            b
        } else {
            ProgressBar::hidden()
        };
        Self { bar }
    }

    /// A line above the bar (or on stderr when the bar is hidden).
    pub fn line(&self, line: &str) {
        if self.bar.is_hidden() {
            eprintln!("{line}");
        } else {
            self.bar.println(line);
        }
    }

    /// `fraction` of the budget spent; the rates are over this process's training time.
    pub fn update(&self, fraction: f64, res: usize, mse: f64, psnr: f64, steps_per_second: f64, samples_per_second: f64) {
        self.bar.set_position((fraction * 1000.0) as u64);
        self.bar.set_message(format!("{res}^3 loss {mse:.5} PSNR {psnr:.2} | {steps_per_second:.1} steps/s {:.2} M samples/s", samples_per_second / 1e6));
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
