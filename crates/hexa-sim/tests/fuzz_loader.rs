//! A bounded, seeded mutation fuzzer past the problem loader: the shipped problem files,
//! mutated by byte flips, deletions, duplications and insertions of hostile tokens (every
//! eighth mutant read from a file as raw bytes, so invalid UTF-8 reaches the loader), must
//! each load or give a one-line error, never panic and never hang; whatever loads (its
//! `[sweep]` table included) must build its controller or refuse it with a one-line error,
//! fly a few control steps, and sample its sweep draws. `HEXA_FUZZ_ITERS` raises the
//! budget.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const TOKENS: &[&str] = &[
    "nan",
    "inf",
    "-inf",
    "-1e400",
    "1e308",
    "0",
    "-0.0",
    "-1",
    "99999999999999999999",
    "\"",
    "[",
    "]",
    "{",
    "}",
    "=",
    ",",
    "\n",
    "\n[[events]]\nat = 1.0\n",
    "\n[vehicle]\n",
    "kind = \"helix\"",
    "rotor_failure = 7",
    "horizon = 0",
    "[]",
    "[[]]",
    "true",
    "'",
    "\u{0}",
    "\u{feff}",
    "é",
    "#",
    "period = 0",
    "dt = 1e-12",
    "duration = 1e9",
];

fn mutate(r: &mut ChaCha8Rng, src: &str) -> Vec<u8> {
    let mut b = src.as_bytes().to_vec();
    for _ in 0..r.random_range(1..4) {
        if b.is_empty() {
            b.extend_from_slice(TOKENS[r.random_range(0..TOKENS.len())].as_bytes());
            continue;
        }
        let at = r.random_range(0..b.len());
        match r.random_range(0..5) {
            0 => b[at] ^= 1 << r.random_range(0..8),
            1 => {
                let end = (at + r.random_range(1..20)).min(b.len());
                b.drain(at..end);
            }
            2 => {
                let end = (at + r.random_range(1..40)).min(b.len());
                let chunk = b[at..end].to_vec();
                b.splice(at..at, chunk);
            }
            _ => {
                let t = TOKENS[r.random_range(0..TOKENS.len())];
                b.splice(at..at, t.bytes());
            }
        }
    }
    b
}

/// A hang guard, not a speed target: a mutant takes milliseconds (loading, building,
/// flying 0.1 s at a short horizon), so only a hang, never a busy machine, trips this.
const HANG: Duration = Duration::from_secs(300);

/// What happened to one mutant: refused with this one-line message, or accepted.
fn try_mutant(bytes: &[u8], from_file: Option<&std::path::Path>) -> Result<(), String> {
    let sweep = match from_file {
        Some(path) => {
            std::fs::write(path, bytes).unwrap();
            hexa_sim::sweep::load(path)
        }
        None => hexa_sim::sweep::parse("fuzz.toml", &String::from_utf8_lossy(bytes), "fuzz"),
    }
    .map_err(|e| e.to_string())?;
    for k in 0..3 {
        // A draw that cannot be set up is an error, never a panic.
        let _ = sweep.sample(k);
    }
    // Fly a few control steps at a short horizon (keep it cheap).
    let p = sweep.problem;
    let h = p.mpc_config().horizon().min(5);
    let d = p.scenario().duration().min(0.1);
    let Ok(p) = p.with_horizon(h).and_then(|p| p.with_duration(d)) else {
        return Ok(());
    };
    match p.run(&mut |_, _| {}) {
        Ok(_) => Ok(()),
        Err(e) => {
            let msg = e.to_string();
            assert!(!msg.contains('\n'), "multi-line controller error: {msg}");
            Ok(())
        }
    }
}

#[test]
fn mutated_problem_files_never_panic() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../problems");
    let sources: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .map(|p| std::fs::read_to_string(p).unwrap())
        .collect();
    let iters: usize = std::env::var("HEXA_FUZZ_ITERS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(4000);
    let mut r = ChaCha8Rng::seed_from_u64(2026);
    let (mut accepted, mut refused) = (0, 0);
    let dir = std::env::temp_dir().join(format!("hexa-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for i in 0..iters {
        let src = &sources[i % sources.len()];
        let bytes = mutate(&mut r, src);
        let file = (i % 8 == 0).then(|| dir.join(format!("m{i}.toml")));
        let (tx, rx) = mpsc::channel();
        let input = bytes.clone();
        let path = file.clone();
        std::thread::spawn(move || {
            let outcome = catch_unwind(AssertUnwindSafe(|| try_mutant(&input, path.as_deref())));
            let _ = tx.send(outcome);
        });
        let outcome = match rx.recv_timeout(HANG) {
            Ok(o) => o,
            Err(_) => panic!(
                "no answer within {HANG:?} on input:\n{}",
                String::from_utf8_lossy(&bytes)
            ),
        };
        if let Some(f) = &file {
            std::fs::remove_file(f).ok();
        }
        match outcome {
            Ok(Ok(())) => accepted += 1,
            Ok(Err(msg)) => {
                assert!(!msg.contains('\n'), "multi-line error: {msg}");
                assert!(msg.contains("fuzz.toml") || msg.contains(".toml"), "{msg}");
                refused += 1;
            }
            Err(_) => panic!("panic on input:\n{}", String::from_utf8_lossy(&bytes)),
        }
    }
    std::fs::remove_dir_all(&dir).ok();
    eprintln!("{iters} mutants: {accepted} accepted (flown), {refused} refused");
    // The fuzzer must exercise both paths to mean anything.
    assert!(
        accepted > 0 && refused > 0,
        "accepted {accepted}, refused {refused}"
    );
}
