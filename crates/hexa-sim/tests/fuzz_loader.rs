//! A bounded, seeded mutation fuzzer over the problem loader: the shipped problem files,
//! mutated by byte flips, deletions, duplications and insertions of hostile tokens, must
//! each load or give a one-line error, never panic; whatever loads must build its
//! controller or refuse it with an error. `HEXA_FUZZ_ITERS` raises the budget.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;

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
    for i in 0..iters {
        let src = &sources[i % sources.len()];
        let bytes = mutate(&mut r, src);
        let outcome = catch_unwind(AssertUnwindSafe(|| {
            let text = String::from_utf8_lossy(&bytes);
            match hexa_sim::parse("fuzz.toml", &text, "fuzz") {
                Ok(p) => {
                    // Building the controller must not panic either (keep it cheap).
                    let h = p.mpc_config().horizon().min(30);
                    if let Ok(p) = p.with_horizon(h) {
                        let _ = p.build_controller();
                    }
                    Ok(())
                }
                Err(e) => Err(e.to_string()),
            }
        }));
        match outcome {
            Ok(Ok(())) => accepted += 1,
            Ok(Err(msg)) => {
                assert!(!msg.contains('\n'), "multi-line error: {msg}");
                assert!(msg.starts_with("fuzz.toml"), "{msg}");
                refused += 1;
            }
            Err(_) => panic!("panic on input:\n{}", String::from_utf8_lossy(&bytes)),
        }
    }
    // The fuzzer must exercise both paths to mean anything.
    assert!(
        accepted > 0 && refused > 0,
        "accepted {accepted}, refused {refused}"
    );
}
