//! A short fuzz run of every target in the test suite (issue 5, part 3): the kept corpus
//! (`fuzz/corpus/<target>/`, seeds and every input that once panicked) is replayed, then a few
//! thousand mutated inputs per target. Long runs: `cnerf fuzz all --minutes 10` (see README).

use cnerf::fuzz::{fuzz, replay, FuzzOptions, TARGETS};
use std::path::Path;
use std::time::Duration;

fn corpus() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus")
}

#[test]
fn corpus_replays_without_panics() {
    for t in TARGETS {
        let found = replay(t, Some(&corpus())).unwrap();
        assert!(found.is_empty(), "{}: {:?}", t.name, found.iter().map(|f| &f.message).collect::<Vec<_>>());
    }
}

#[test]
fn short_fuzz_run_finds_no_panics() {
    for t in TARGETS {
        let opts = FuzzOptions { duration: Duration::from_secs(3), max_execs: 3000, seed: 7, corpus_dir: Some(corpus()), crashes_dir: None, hang_after: None };
        let r = fuzz(t, &opts).unwrap();
        eprintln!("fuzz {:<22} {:>6} execs in {:.1} s, {} accepted, {} panics", t.name, r.execs, r.seconds, r.ok, r.panics.len());
        assert!(r.execs > r.seeds as u64, "{}: no mutated inputs ran", t.name);
        assert!(r.panics.is_empty(), "{}: {:?}", t.name, r.panics.iter().map(|f| &f.message).collect::<Vec<_>>());
    }
}
