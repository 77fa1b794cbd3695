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

    /// Rows of a `log.csv` written by [`RunLog::to_csv`] (a resumed run continues its curve);
    /// `None` if the file is missing or not in that format.
    pub fn read_csv(path: &Path) -> Option<Vec<LogRow>> {
        let text = std::fs::read_to_string(path).ok()?;
        let mut lines = text.lines();
        if lines.next()? != "seconds,step,resolution,train_loss,test_psnr,scene" {
            return None;
        }
        lines
            .map(|l| {
                let f: Vec<&str> = l.splitn(6, ',').collect();
                if f.len() != 6 {
                    return None;
                }
                Some(LogRow { seconds: f[0].parse().ok()?, step: f[1].parse().ok()?, resolution: f[2].parse().ok()?, train_loss: f[3].parse().ok()?, test_psnr: f[4].parse().ok()?, scene: f[5].to_string() })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_round_trip() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("log.csv");
        let log = RunLog { rows: vec![LogRow { seconds: 1.5, step: 10, resolution: 16, train_loss: 0.25, test_psnr: f64::NAN, scene: "a_b".into() }], eval_seconds: 0.0 };
        log.write_csv(&p).unwrap();
        let back = RunLog::read_csv(&p).unwrap();
        assert_eq!(back.len(), 1);
        assert_eq!((back[0].step, back[0].resolution, back[0].scene.as_str()), (10, 16, "a_b"));
        assert!(back[0].test_psnr.is_nan());
        std::fs::write(&p, "x\n").unwrap();
        assert!(RunLog::read_csv(&p).is_none());
    }
}
