//! Shared fixtures for integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

/// `../shared/data/<name>` beside the repository, if present. Absent data prints a visible SKIPPED
/// line, and fails the test when `CNERF_REQUIRE_DATA=1`.
pub fn shared_dataset(name: &str) -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data").join(name);
    if p.join("transforms_train.json").is_file() {
        return Some(p);
    }
    if std::env::var("CNERF_REQUIRE_DATA").as_deref() == Ok("1") {
        panic!("shared dataset {} is required (CNERF_REQUIRE_DATA=1) but missing", p.display());
    }
    eprintln!("SKIPPED: shared dataset {} not present", p.display());
    None
}

/// Path of the built `cnerf` binary.
pub fn cnerf_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_cnerf"))
}

/// Run `cnerf ARGS`, assert that it succeeds, and return its stdout.
pub fn run_ok(args: &[&str]) -> String {
    let out = assert_cmd::Command::new(cnerf_bin()).args(args).assert().success();
    String::from_utf8_lossy(&out.get_output().stdout).to_string()
}

/// The whole-image PSNR of `cnerf eval`'s summary line (`PSNR x dB ...`).
pub fn eval_psnr(text: &str) -> f64 {
    let line = text.lines().find(|l| l.starts_with("PSNR")).unwrap_or_else(|| panic!("no PSNR line in {text}"));
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}
