//! A mutation fuzzer for cnerf's readers that runs on stable Rust (cargo-fuzz needs nightly).
//!
//! Each [`Target`] is one function from bytes to `Result<(), String>`: an `Err` is a graceful
//! refusal (what every malformed input must get), a panic is a bug. The engine
//!
//! 1. loads the seeds: the target's built-in ones plus every file in `fuzz/corpus/<target>/`;
//! 2. repeatedly picks a corpus entry, applies 1–8 stacked mutations (bit flips, interesting bytes
//!    and integers, deletions, duplications, splices with another entry, dictionary tokens, numbers
//!    replaced by extreme literals such as `1e309`, `-0`, `NaN`, `18446744073709551616`);
//! 3. runs the target under `catch_unwind` (a panic hook records message and location);
//! 4. keeps any input whose *outcome signature* (`ok`, or the error text with digits folded) is new,
//!    a cheap stand-in for coverage feedback without compiler instrumentation;
//! 5. writes every panicking (or slower than [`SLOW_EXEC`]) input to `fuzz/crashes/<target>/`.
//!
//! Adding a target is one function plus one line in [`targets::TARGETS`].

pub mod targets;

use rand::{Rng, SeedableRng};
use std::collections::HashSet;
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, Once};
use std::time::{Duration, Instant};

pub use targets::{target, TARGETS};

/// An input taking longer than this is recorded as slow (a possible hang).
pub const SLOW_EXEC: Duration = Duration::from_secs(2);
/// At most this many inputs are kept in the live corpus.
const CORPUS_MAX: usize = 4096;
/// Largest input the mutators grow to.
const MAX_LEN: usize = 64 * 1024;

/// What kind of bytes a target reads (picks the dictionary and mutator mix).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputKind {
    Text,
    Binary,
}

/// One fuzz target.
pub struct Target {
    pub name: &'static str,
    pub kind: InputKind,
    /// Tokens spliced into inputs (keywords, field names, punctuation).
    pub dict: &'static [&'static str],
    /// Prepare fixture files in the target's scratch directory (once per run).
    pub setup: fn(&Path) -> Result<(), String>,
    /// Built-in seed inputs (valid files of the format).
    pub seeds: fn(&Path) -> Vec<Vec<u8>>,
    /// Run the reader on one input; `Err` is a graceful refusal.
    pub run: fn(&Path, &[u8]) -> Result<(), String>,
}

/// Options of one fuzz run.
#[derive(Clone, Debug)]
pub struct FuzzOptions {
    /// Stop after this long ...
    pub duration: Duration,
    /// ... or after this many executions (whichever comes first).
    pub max_execs: u64,
    pub seed: u64,
    /// `fuzz/corpus` (the target's seeds are in `<corpus>/<target>/`).
    pub corpus_dir: Option<PathBuf>,
    /// Where panicking inputs are written (`<crashes>/<target>/`); `None`: not written.
    pub crashes_dir: Option<PathBuf>,
    /// Abort the process (exit code 3) when one execution runs longer than this (a hang), after
    /// writing the input to the crashes directory. `None`: no watchdog.
    pub hang_after: Option<Duration>,
}

/// The input being executed and since when (for the hang watchdog).
static CURRENT: Mutex<Option<(Instant, Vec<u8>)>> = Mutex::new(None);

/// A panicking or slow input.
#[derive(Clone, Debug)]
pub struct Finding {
    pub message: String,
    pub input: Vec<u8>,
    pub saved: Option<PathBuf>,
}

/// What a run did.
#[derive(Clone, Debug, Default)]
pub struct FuzzReport {
    pub target: String,
    pub execs: u64,
    pub seconds: f64,
    /// Inputs accepted (`Ok`) and refused (`Err`).
    pub ok: u64,
    pub refused: u64,
    pub panics: Vec<Finding>,
    pub slow: Vec<Finding>,
    /// Entries in the live corpus at the end, and distinct outcome signatures seen.
    pub corpus: usize,
    pub signatures: usize,
    /// Seed files that were replayed before mutating.
    pub seeds: usize,
}

static PANIC_MSG: Mutex<Option<String>> = Mutex::new(None);
/// Number of `catch` calls in progress: while non-zero, panics are recorded instead of printed.
static CATCHING: AtomicUsize = AtomicUsize::new(0);
static HOOK: Once = Once::new();

/// Run `f` with panics caught; the panic's message and location are returned as the error.
/// (One process-wide hook is installed once; outside `catch` it defers to the previous hook.)
pub fn catch<R>(f: impl FnOnce() -> R) -> Result<R, String> {
    HOOK.call_once(|| {
        let prev = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if CATCHING.load(Ordering::SeqCst) == 0 {
                return prev(info);
            }
            let msg = if let Some(s) = info.payload().downcast_ref::<&str>() {
                s.to_string()
            } else if let Some(s) = info.payload().downcast_ref::<String>() {
                s.clone()
            } else {
                "panic".to_string()
            };
            let loc = info.location().map(|l| format!("{}:{}", l.file(), l.line())).unwrap_or_default();
            let mut g = PANIC_MSG.lock().unwrap_or_else(|e| e.into_inner());
            if g.is_none() {
                *g = Some(format!("{msg} at {loc}"));
            }
        }));
    });
    CATCHING.fetch_add(1, Ordering::SeqCst);
    *PANIC_MSG.lock().unwrap_or_else(|e| e.into_inner()) = None;
    let r = std::panic::catch_unwind(AssertUnwindSafe(f));
    CATCHING.fetch_sub(1, Ordering::SeqCst);
    r.map_err(|_| PANIC_MSG.lock().unwrap_or_else(|e| e.into_inner()).take().unwrap_or_else(|| "panic".into()))
}

/// Outcome signature: `ok`, or the words of the error message that do not occur in the input (so
/// echoed field values, file names and numbers do not count as new behaviour), in order.
/// The scratch directory's path is removed first; at most 8 words count.
fn signature(r: &Result<(), String>, input: &[u8], scratch: &str) -> String {
    match r {
        Ok(()) => "ok".into(),
        Err(e) => {
            let e = e.replace(scratch, "");
            let text = String::from_utf8_lossy(input);
            let mut out: Vec<&str> = vec![];
            for w in e.split(|c: char| !c.is_ascii_alphabetic()) {
                if w.len() >= 2 && !text.contains(w) && out.last() != Some(&w) && out.len() < 8 {
                    out.push(w);
                }
            }
            out.join(" ")
        }
    }
}

fn fnv(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x100_0000_01b3);
    }
    h
}

/// Extreme number literals for text formats.
const NUMBERS: &[&str] = &[
    "0", "-0", "1", "-1", "0.0", "-0.0", "1e309", "-1e309", "1e-320", "1e-45", "3.4028236e38", "-3.4028236e38", "1e30", "-1e30", "NaN", "nan", "inf",
    "-inf", "Infinity", "2147483648", "4294967296", "4294967297", "9223372036854775807", "-9223372036854775808", "18446744073709551615",
    "18446744073709551616", "1e400", "0.5", "2", "3", "255", "65536", "1000000000", "-2", "1.0e10", ".5", "1.", "0x10", "1_000",
];

/// Interesting little-endian integers for binary formats.
const INTS: &[u64] = &[0, 1, 2, 3, 4, 7, 8, 15, 16, 255, 256, 4095, 4096, 65535, 65536, 0x7fff_ffff, 0x8000_0000, 0xffff_ffff, 1 << 32, u64::MAX, u64::MAX - 7, i64::MAX as u64, 100_000_000];

/// The byte spans of a text input that look like numbers.
fn number_spans(input: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = vec![];
    let mut i = 0;
    while i < input.len() {
        if input[i].is_ascii_digit() || (input[i] == b'-' && input.get(i + 1).is_some_and(|c| c.is_ascii_digit())) {
            let s = i;
            i += 1;
            while i < input.len() && (input[i].is_ascii_digit() || matches!(input[i], b'.' | b'e' | b'E' | b'+' | b'-')) {
                i += 1;
            }
            spans.push((s, i));
        } else {
            i += 1;
        }
    }
    spans
}

/// Apply one random mutation to `buf`. `other` is another corpus entry for splicing.
fn mutate_once(rng: &mut impl Rng, buf: &mut Vec<u8>, other: &[u8], kind: InputKind, dict: &[&str]) {
    let len = buf.len();
    let pos = |rng: &mut dyn rand::RngCore, n: usize| if n == 0 { 0 } else { rng.random_range(0..n) };
    let choice = rng.random_range(0..14);
    match choice {
        0 if len > 0 => {
            let i = pos(rng, len);
            buf[i] ^= 1 << rng.random_range(0..8);
        }
        1 if len > 0 => {
            let i = pos(rng, len);
            buf[i] = rng.random();
        }
        2 if len > 0 => {
            let i = pos(rng, len);
            buf[i] = *[0u8, 0xff, 0x7f, 0x80, b'"', b'{', b'}', b'[', b']', b',', b':', b'(', b')', b'\\', b'\n', b' ', b'0', b'-', b'.', b'e']
                .get(rng.random_range(0..20))
                .unwrap_or(&0);
        }
        3 if len > 0 => {
            // delete a range
            let a = pos(rng, len);
            let n = rng.random_range(1..=(len - a).min(64));
            buf.drain(a..a + n);
        }
        4 if len > 0 && len < MAX_LEN => {
            // duplicate a range
            let a = pos(rng, len);
            let n = rng.random_range(1..=(len - a).min(256));
            let chunk: Vec<u8> = buf[a..a + n].to_vec();
            let at = pos(rng, len + 1);
            buf.splice(at..at, chunk);
        }
        5 if !other.is_empty() && len < MAX_LEN => {
            // splice a range of another entry in (replacing a range of this one)
            let a = pos(rng, other.len());
            let n = rng.random_range(1..=(other.len() - a).min(512));
            let at = pos(rng, len + 1);
            let del = rng.random_range(0..=(len - at).min(64));
            buf.splice(at..at + del, other[a..a + n].iter().copied());
        }
        6 if !other.is_empty() => {
            // crossover: head of this, tail of the other
            let a = pos(rng, len + 1);
            let b = pos(rng, other.len() + 1);
            buf.truncate(a);
            buf.extend_from_slice(&other[b..]);
            buf.truncate(MAX_LEN);
        }
        7 if !dict.is_empty() && len < MAX_LEN => {
            let t = dict[rng.random_range(0..dict.len())].as_bytes();
            let at = pos(rng, len + 1);
            buf.splice(at..at, t.iter().copied());
        }
        8 | 9 if kind == InputKind::Text => {
            // replace a number literal with an extreme one
            let spans = number_spans(buf);
            let lit = NUMBERS[rng.random_range(0..NUMBERS.len())].as_bytes();
            if spans.is_empty() {
                let at = pos(rng, len + 1);
                buf.splice(at..at, lit.iter().copied());
            } else {
                let (a, b) = spans[rng.random_range(0..spans.len())];
                buf.splice(a..b, lit.iter().copied());
            }
        }
        8 | 9 if len > 0 => {
            // overwrite an interesting integer (le, 1/2/4/8 bytes), often at the start (headers)
            let v = INTS[rng.random_range(0..INTS.len())];
            let w = [1usize, 2, 4, 8][rng.random_range(0..4)];
            let at = if rng.random_bool(0.3) { 0 } else { pos(rng, len) };
            for k in 0..w {
                if at + k < len {
                    buf[at + k] = (v >> (8 * k)) as u8;
                }
            }
        }
        10 if len > 0 => {
            buf.truncate(pos(rng, len));
        }
        11 if len > 1 => {
            // swap two bytes
            let (a, b) = (pos(rng, len), pos(rng, len));
            buf.swap(a, b);
        }
        12 if len > 0 && kind == InputKind::Binary => {
            // add or subtract a small value
            let i = pos(rng, len);
            buf[i] = buf[i].wrapping_add(rng.random_range(1..=16u8).wrapping_mul(if rng.random() { 1 } else { 255 }));
        }
        _ => {
            if len < MAX_LEN {
                let n = rng.random_range(1..=8);
                let at = pos(rng, len + 1);
                let bytes: Vec<u8> = (0..n).map(|_| if kind == InputKind::Text { rng.random_range(0x20..0x7f) } else { rng.random() }).collect();
                buf.splice(at..at, bytes);
            }
        }
    }
}

/// Seed inputs of a target: built-in ones and the files of `<corpus>/<target>/` (sorted by name).
pub fn load_seeds(t: &Target, scratch: &Path, corpus_dir: Option<&Path>) -> Vec<Vec<u8>> {
    let mut seeds = (t.seeds)(scratch);
    if let Some(dir) = corpus_dir {
        let d = dir.join(t.name);
        if let Ok(rd) = std::fs::read_dir(&d) {
            let mut files: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_file()).collect();
            files.sort();
            for f in files {
                if let Ok(b) = std::fs::read(&f) {
                    seeds.push(b);
                }
            }
        }
    }
    seeds
}

fn record(kind: &str, t: &Target, crashes: Option<&Path>, message: String, input: &[u8]) -> Finding {
    let saved = crashes.and_then(|dir| {
        let d = dir.join(t.name);
        std::fs::create_dir_all(&d).ok()?;
        let p = d.join(format!("{kind}-{:016x}", fnv(input)));
        std::fs::write(&p, input).ok()?;
        std::fs::write(p.with_extension("txt"), &message).ok()?;
        Some(p)
    });
    Finding { message, input: input.to_vec(), saved }
}

/// Fuzz one target.
pub fn fuzz(t: &Target, opts: &FuzzOptions) -> Result<FuzzReport, String> {
    let scratch_dir = tempfile::Builder::new().prefix(&format!("cnerf-fuzz-{}-", t.name)).tempdir().map_err(|e| format!("scratch directory: {e}"))?;
    let scratch = scratch_dir.path();
    (t.setup)(scratch).map_err(|e| format!("{}: setup: {e}", t.name))?;
    let seeds = load_seeds(t, scratch, opts.corpus_dir.as_deref());
    let mut rng = rand_pcg::Pcg64::seed_from_u64(opts.seed ^ fnv(t.name.as_bytes()));
    let mut report = FuzzReport { target: t.name.into(), seeds: seeds.len(), ..Default::default() };
    let mut sigs: HashSet<String> = HashSet::new();
    let mut seen_panics: HashSet<String> = HashSet::new();
    let mut corpus: Vec<Vec<u8>> = vec![];
    let start = Instant::now();
    let crashes = opts.crashes_dir.as_deref();
    let scratch_str = scratch.display().to_string();
    let debug_sigs = std::env::var_os("CNERF_FUZZ_SIGNATURES").is_some();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    if let Some(limit) = opts.hang_after {
        let (stop, name, dir) = (stop.clone(), t.name, crashes.map(Path::to_path_buf));
        std::thread::spawn(move || {
            while !stop.load(Ordering::SeqCst) {
                std::thread::sleep(Duration::from_millis(500));
                let g = CURRENT.lock().unwrap_or_else(|e| e.into_inner());
                if let Some((t0, input)) = g.as_ref() {
                    if t0.elapsed() > limit {
                        let saved = dir.as_ref().map(|d| {
                            let p = d.join(name).join(format!("hang-{:016x}", fnv(input)));
                            let _ = std::fs::create_dir_all(d.join(name));
                            let _ = std::fs::write(&p, input);
                            p.display().to_string()
                        });
                        eprintln!("fuzz {name}: one execution ran longer than {:.0} s (a hang); input saved to {}", limit.as_secs_f64(), saved.unwrap_or_default());
                        std::process::exit(3);
                    }
                }
            }
        });
    }
    let mut exec = |input: &[u8], report: &mut FuzzReport, corpus: &mut Vec<Vec<u8>>, always_keep: bool| {
        let t0 = Instant::now();
        if opts.hang_after.is_some() {
            *CURRENT.lock().unwrap_or_else(|e| e.into_inner()) = Some((t0, input.to_vec()));
        }
        let r = catch(|| (t.run)(scratch, input));
        if opts.hang_after.is_some() {
            *CURRENT.lock().unwrap_or_else(|e| e.into_inner()) = None;
        }
        let dt = t0.elapsed();
        report.execs += 1;
        match r {
            Err(msg) => {
                // one finding per distinct panic site
                let site = msg.rsplit(" at ").next().unwrap_or(&msg).to_string();
                if seen_panics.insert(site) {
                    report.panics.push(record("panic", t, crashes, msg, input));
                }
            }
            Ok(res) => {
                if res.is_ok() {
                    report.ok += 1;
                } else {
                    report.refused += 1;
                }
                let sig = signature(&res, input, &scratch_str);
                let new = !sigs.contains(&sig);
                if new {
                    if debug_sigs {
                        eprintln!("new outcome: {sig}\n    {}", res.as_ref().err().map(|e| e.as_str()).unwrap_or("ok"));
                    }
                    sigs.insert(sig);
                }
                if (new || always_keep) && corpus.len() < CORPUS_MAX {
                    corpus.push(input.to_vec());
                }
            }
        }
        if dt > SLOW_EXEC {
            report.slow.push(record("slow", t, crashes, format!("{:.1} s", dt.as_secs_f64()), input));
        }
    };
    for s in &seeds {
        exec(s, &mut report, &mut corpus, true);
    }
    if corpus.is_empty() {
        corpus.push(Vec::new());
    }
    while report.execs < opts.max_execs && start.elapsed() < opts.duration {
        let a = rng.random_range(0..corpus.len());
        let b = rng.random_range(0..corpus.len());
        let mut buf = corpus[a].clone();
        let other = corpus[b].clone();
        let n = 1 << rng.random_range(0..4);
        for _ in 0..n {
            mutate_once(&mut rng, &mut buf, &other, t.kind, t.dict);
        }
        exec(&buf, &mut report, &mut corpus, false);
    }
    stop.store(true, Ordering::SeqCst);
    report.seconds = start.elapsed().as_secs_f64();
    report.corpus = corpus.len();
    report.signatures = sigs.len();
    Ok(report)
}

/// Replay every seed of a target once (the regression check over the kept corpus).
pub fn replay(t: &Target, corpus_dir: Option<&Path>) -> Result<Vec<Finding>, String> {
    let scratch_dir = tempfile::Builder::new().prefix(&format!("cnerf-fuzz-{}-", t.name)).tempdir().map_err(|e| format!("scratch directory: {e}"))?;
    (t.setup)(scratch_dir.path())?;
    let mut out = vec![];
    for s in load_seeds(t, scratch_dir.path(), corpus_dir) {
        if let Err(msg) = catch(|| (t.run)(scratch_dir.path(), &s)) {
            out.push(Finding { message: msg, input: s, saved: None });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn catch_reports_message_and_location() {
        let e = catch(|| -> u32 { panic!("boom {}", 7) }).unwrap_err();
        assert!(e.starts_with("boom 7 at ") && e.contains("fuzz/mod.rs"), "{e}");
        assert_eq!(catch(|| 3).unwrap(), 3);
    }

    #[test]
    fn signatures_drop_echoed_input() {
        assert_eq!(signature(&Err("/tmp/x/a.ron: bad at line 12 col 3".into()), b"", "/tmp/x"), "ron bad at line col");
        assert_eq!(signature(&Err("unknown field `abcd`, expected `name`".into()), b"(abcd: 1)", "/tmp/x"), "unknown field expected name");
        assert_eq!(signature(&Ok(()), b"x", ""), "ok");
    }

    #[test]
    fn mutations_stay_bounded() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        let mut b = b"{\"a\": 1.5, \"b\": [1, 2]}".to_vec();
        for _ in 0..20_000 {
            mutate_once(&mut rng, &mut b, b"[0]", InputKind::Text, &["\"frames\""]);
            assert!(b.len() <= MAX_LEN + 600);
        }
    }
}
