//! Error against run time: rows logged during training, written as CSV and JSON.

use crate::io::atomic_write;
use serde::Serialize;
use std::path::Path;

/// One evaluation point of a run.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct LogRow {
    /// Training seconds (evaluation time excluded).
    pub seconds: f64,
    pub step: u64,
    /// Volume resolution (vertices per axis) at this point.
    pub resolution: usize,
    /// Mean training loss since the previous row.
    pub train_loss: f64,
    /// Mean test PSNR over the fixed evaluation views (dB).
    pub test_psnr: f64,
    /// Scene the row belongs to.
    pub scene: String,
}

/// The log of a run.
#[derive(Clone, Debug, Default, Serialize)]
pub struct RunLog {
    pub rows: Vec<LogRow>,
    /// Seconds spent evaluating (not counted in `seconds`).
    pub eval_seconds: f64,
}

impl RunLog {
    pub fn to_csv(&self) -> String {
        let mut s = String::from("seconds,step,resolution,train_loss,test_psnr,scene\n");
        for r in &self.rows {
            s.push_str(&format!("{:.3},{},{},{:.6e},{:.3},{}\n", r.seconds, r.step, r.resolution, r.train_loss, r.test_psnr, r.scene));
        }
        s
    }

    pub fn write_csv(&self, path: &Path) -> std::io::Result<()> {
        atomic_write(path, self.to_csv().as_bytes())
    }
}
