//! `cnerf fuzz` (hidden): mutation fuzzing of the file readers, see [`crate::fuzz`].

use crate::fuzz::{fuzz, FuzzOptions, TARGETS};
use clap::Args;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Args, Debug)]
pub struct FuzzArgs {
    /// Target names (see --list), or `all`.
    pub targets: Vec<String>,
    /// List the targets.
    #[arg(long)]
    pub list: bool,
    /// Minutes per target.
    #[arg(long, conflicts_with = "seconds")]
    pub minutes: Option<f64>,
    /// Seconds per target (default 10).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Stop a target after this many executions.
    #[arg(long, default_value_t = u64::MAX)]
    pub execs: u64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Seed corpus directory (`<dir>/<target>/*`).
    #[arg(long, default_value = "fuzz/corpus")]
    pub corpus: PathBuf,
    /// Where panicking inputs are written (`<dir>/<target>/`).
    #[arg(long, default_value = "fuzz/crashes")]
    pub crashes: PathBuf,
}

pub fn run(a: &FuzzArgs) -> anyhow::Result<()> {
    if a.list {
        for t in TARGETS {
            println!("{}", t.name);
        }
        return Ok(());
    }
    let names: Vec<&str> = if a.targets.iter().any(|t| t == "all") || a.targets.is_empty() { TARGETS.iter().map(|t| t.name).collect() } else { a.targets.iter().map(|s| s.as_str()).collect() };
    let secs = a.minutes.map(|m| m * 60.0).or(a.seconds).unwrap_or(10.0);
    anyhow::ensure!(secs.is_finite() && secs >= 0.0, "--minutes / --seconds must be a non-negative number");
    let mut panics = 0;
    println!("{:<22} {:>10} {:>8} {:>9} {:>9} {:>7} {:>6} {:>7} {:>5}", "target", "execs", "minutes", "accepted", "refused", "panics", "slow", "corpus", "sigs");
    for n in names {
        let t = crate::fuzz::target(n).ok_or_else(|| anyhow::anyhow!("unknown fuzz target `{n}` (try --list)"))?;
        let opts = FuzzOptions { duration: Duration::from_secs_f64(secs), max_execs: a.execs, seed: a.seed, corpus_dir: Some(a.corpus.clone()), crashes_dir: Some(a.crashes.clone()), hang_after: Some(Duration::from_secs(60)) };
        let r = fuzz(t, &opts).map_err(|e| anyhow::anyhow!(e))?;
        println!(
            "{:<22} {:>10} {:>8.2} {:>9} {:>9} {:>7} {:>6} {:>7} {:>5}",
            r.target,
            r.execs,
            r.seconds / 60.0,
            r.ok,
            r.refused,
            r.panics.len(),
            r.slow.len(),
            r.corpus,
            r.signatures
        );
        for f in r.panics.iter().chain(&r.slow) {
            println!("  {}: {}", f.saved.as_ref().map(|p| p.display().to_string()).unwrap_or_default(), f.message);
        }
        panics += r.panics.len();
    }
    anyhow::ensure!(panics == 0, "{panics} panicking input(s) found");
    Ok(())
}
