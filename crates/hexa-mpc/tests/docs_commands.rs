//! The commands of the README and of `docs/` run as written. Every fenced `sh` block says
//! whether it runs: ```` ```sh run ```` (and `exit=N` when the command is meant to end
//! with status N, as a diverging flight does), or ```` ```sh norun: why ```` . This test
//! runs every `run` block in a scratch directory that holds the repository's `problems/`,
//! and fails on a block that says neither or ends with another status.
//!
//! `cargo run --release -p hexa-mpc --` and a leading `hexa-mpc` stand for the binary
//! cargo builds for this test (the same program, built with the test profile), so that the
//! test does not start a release build of its own.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

struct Block {
    page: String,
    line: usize,
    info: String,
    text: String,
}

fn blocks(page: &Path) -> Vec<Block> {
    let text = std::fs::read_to_string(page).unwrap();
    let name = page
        .strip_prefix(root())
        .unwrap_or(page)
        .display()
        .to_string();
    let mut out = Vec::new();
    let mut open: Option<Block> = None;
    for (i, line) in text.lines().enumerate() {
        let fence = line.trim_start().strip_prefix("```");
        match (&mut open, fence) {
            (None, Some(info)) => {
                open = Some(Block {
                    page: name.clone(),
                    line: i + 1,
                    info: info.trim().to_string(),
                    text: String::new(),
                });
            }
            (Some(_), Some(_)) => out.push(open.take().unwrap()),
            (Some(b), None) => {
                b.text.push_str(line);
                b.text.push('\n');
            }
            (None, None) => {}
        }
    }
    out
}

fn pages() -> Vec<PathBuf> {
    let mut v = vec![root().join("README.md")];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root().join("docs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    docs.sort();
    v.extend(docs);
    v
}

/// What a block's info string asks: `None` for a block that is not shell.
fn expected_status(b: &Block) -> Option<Result<Option<i32>, String>> {
    let mut words = b.info.split_whitespace();
    if !matches!(words.next(), Some("sh" | "bash" | "console" | "shell")) {
        return None;
    }
    let rest: Vec<&str> = words.collect();
    Some(match rest.first().copied() {
        Some("run") => {
            let status = rest
                .iter()
                .find_map(|w| w.strip_prefix("exit="))
                .map_or(Ok(0), str::parse)
                .map_err(|_| format!("{}:{}: a bad exit=", b.page, b.line));
            status.map(Some)
        }
        Some(w) if w.starts_with("norun:") && rest.len() > 1 => Ok(None),
        _ => Err(format!(
            "{}:{}: a shell block must say `run` or `norun: why` after its language",
            b.page, b.line
        )),
    })
}

fn scratch() -> PathBuf {
    let d = std::env::temp_dir().join(format!("hexa-docs-commands-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    #[cfg(unix)]
    std::os::unix::fs::symlink(root().join("problems"), d.join("problems")).unwrap();
    d
}

#[test]
fn every_shell_block_of_the_docs_says_whether_it_runs_and_the_runnable_ones_run() {
    let exe = env!("CARGO_BIN_EXE_hexa-mpc");
    let dir = scratch();
    let mut problems = Vec::new();
    let mut ran = 0;
    for page in pages() {
        for b in blocks(&page) {
            let Some(status) = expected_status(&b) else {
                continue;
            };
            let expected = match status {
                Ok(Some(s)) => s,
                Ok(None) => continue,
                Err(e) => {
                    problems.push(e);
                    continue;
                }
            };
            let script: String = b
                .text
                .lines()
                .map(|l| {
                    let l = l.replace("cargo run --release -p hexa-mpc --", "\"$HEXA_MPC\"");
                    match l.strip_prefix("hexa-mpc ") {
                        Some(rest) => format!("\"$HEXA_MPC\" {rest}"),
                        None => l,
                    }
                })
                .collect::<Vec<_>>()
                .join("\n");
            let o = Command::new("sh")
                .arg("-c")
                .arg(format!("set -e\n{script}"))
                .env("HEXA_MPC", exe)
                .current_dir(&dir)
                .output()
                .unwrap();
            ran += 1;
            let got = o.status.code().unwrap_or(-1);
            if got != expected {
                problems.push(format!(
                    "{}:{}: exit status {got}, expected {expected}: {}",
                    b.page,
                    b.line,
                    String::from_utf8_lossy(&o.stderr)
                        .lines()
                        .last()
                        .unwrap_or("")
                ));
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(problems.is_empty(), "{problems:#?}");
    // The README's first flight and check, at the least.
    assert!(ran >= 2, "only {ran} blocks ran");
}
