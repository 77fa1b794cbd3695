//! `cnerf compare RUN… --out DIR`: runs side by side as error against run time. One plot with every
//! run's PSNR curve (`DIR/psnr_vs_time.png`, labelled by run directory), and a table
//! (`DIR/compare.md`, also printed): PSNR at each of `--at` seconds (the last evaluation at or
//! before it; each run's own eval views, from its `log.csv`), samples/s, the training state's bytes
//! and the scene file's bytes. `bench/encodings.sh` trains each encoding and calls it.

use crate::metrics::{plot_psnr_vs_time, LogRow, RunLog};
use anyhow::{bail, Context};
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct CompareArgs {
    /// Run directories (from `cnerf train` / `cnerf fit`), one scene each.
    #[arg(required = true, num_args = 1..)]
    pub runs: Vec<PathBuf>,
    /// Output directory for the plot and the table.
    #[arg(long)]
    pub out: PathBuf,
    /// Training seconds to tabulate.
    #[arg(long, value_delimiter = ',', default_value = "15,60,120,300")]
    pub at: Vec<f64>,
}

/// One run's row of the table.
struct RunRow {
    label: String,
    psnr_at: Vec<Option<f64>>,
    samples_per_second: f64,
    training_bytes: u64,
    file_bytes: u64,
}

fn name_of(p: &std::path::Path) -> String {
    p.canonicalize().unwrap_or(p.to_path_buf()).file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| p.display().to_string())
}

pub fn run(a: &CompareArgs) -> anyhow::Result<()> {
    let mut curves: Vec<LogRow> = vec![];
    let mut rows = vec![];
    for dir in &a.runs {
        let label = name_of(dir);
        let log = RunLog::read_csv(&dir.join("log.csv")).with_context(|| format!("{}: no readable log.csv (is it a run directory?)", dir.display()))?;
        let sp = dir.join("summary.json");
        let s: serde_json::Value = serde_json::from_slice(&std::fs::read(&sp).with_context(|| format!("reading {}", sp.display()))?).with_context(|| format!("parsing {}", sp.display()))?;
        let scenes = s["scenes"].as_array().map(|v| v.len()).unwrap_or(0);
        if scenes != 1 {
            bail!("{}: compare takes runs of one scene each (this one has {scenes})", dir.display());
        }
        let sc = &s["scenes"][0];
        let file = sc["volume_file"].as_str().map(PathBuf::from);
        let file_bytes = file.and_then(|f| std::fs::metadata(f).ok()).map_or(0, |m| m.len());
        let psnr_at = a.at.iter().map(|&t| log.iter().rfind(|r| r.seconds <= t * 1.02 && r.test_psnr.is_finite()).map(|r| r.test_psnr)).collect();
        rows.push(RunRow { label: label.clone(), psnr_at, samples_per_second: s["samples_per_second"].as_f64().unwrap_or(f64::NAN), training_bytes: sc["training_bytes"].as_u64().unwrap_or(0), file_bytes });
        curves.extend(log.into_iter().map(|r| LogRow { scene: label.clone(), ..r }));
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    plot_psnr_vs_time(&a.out.join("psnr_vs_time.png"), &curves, "test PSNR vs training time")?;
    let mut t = String::from("| run |");
    for s in &a.at {
        t.push_str(&format!(" {s} s |"));
    }
    t.push_str(" M samples/s | training state | file |\n|---|");
    t.push_str(&"---|".repeat(a.at.len() + 3));
    t.push('\n');
    for r in &rows {
        t.push_str(&format!("| {} |", r.label));
        for p in &r.psnr_at {
            t.push_str(&match p {
                Some(p) => format!(" {p:.2} dB |"),
                None => " — |".into(),
            });
        }
        t.push_str(&format!(" {:.2} | {:.1} MB | {:.1} MB |\n", r.samples_per_second / 1e6, r.training_bytes as f64 / 1e6, r.file_bytes as f64 / 1e6));
    }
    t.push_str("\nPSNR: each run's evaluation views during training (the last evaluation at or before the time), on its training clock (evaluation excluded).\n");
    crate::io::atomic_write(&a.out.join("compare.md"), t.as_bytes())?;
    print!("{t}");
    println!("plot {}", a.out.join("psnr_vs_time.png").display());
    Ok(())
}
