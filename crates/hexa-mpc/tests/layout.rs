//! The workspace's source layout keeps its shape: within each crate no two sibling
//! modules import each other, directly or round a circle (`crate::a::…` or `super::b`
//! from inside `a`), and no source file outside its tests passes `MAX_LINES`. Read from
//! the sources themselves, so a change that closes a circle fails here, naming it.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

/// A file past this (its `#[cfg(test)]` module not counted) does several jobs.
const MAX_LINES: usize = 620;

type ModPath = Vec<String>;

fn crates_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("directory entry").path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The module a file under `src` is: `a/b.rs` and `a/b/mod.rs` are `a::b`; `lib.rs` and
/// `main.rs` the crate root.
fn module_of(src: &Path, file: &Path) -> ModPath {
    let rel = file
        .strip_prefix(src)
        .expect("under src")
        .with_extension("");
    let mut parts: ModPath = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    if matches!(
        parts.last().map(String::as_str),
        Some("mod" | "lib" | "main")
    ) {
        parts.pop();
    }
    parts
}

/// The code of a file without its test module and its comments.
fn code(text: &str) -> String {
    let body = text.split("#[cfg(test)]\nmod tests").next().unwrap_or(text);
    body.lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The paths that follow each `prefix` (`crate::a::b` gives `[a, b]`).
fn paths_after(code: &str, prefix: &str) -> Vec<ModPath> {
    let mut out = Vec::new();
    for (i, _) in code.match_indices(prefix) {
        if code[..i]
            .chars()
            .last()
            .is_some_and(|c| c.is_alphanumeric() || c == '_' || c == '$')
        {
            continue;
        }
        let rest = &code[i + prefix.len()..];
        let path: String = rest
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_' || *c == ':')
            .collect();
        let parts: ModPath = path
            .split("::")
            .filter(|s| !s.is_empty())
            .map(str::to_string)
            .collect();
        if !parts.is_empty() {
            out.push(parts);
        }
    }
    out
}

/// Edges between sibling modules: from the sibling holding the importing file to the one
/// imported.
fn sibling_edges(modules: &BTreeMap<ModPath, String>) -> BTreeSet<(ModPath, ModPath)> {
    let mut edges = BTreeSet::new();
    for (m, text) in modules {
        let code = code(text);
        let mut targets = paths_after(&code, "crate::");
        for p in paths_after(&code, "super::") {
            if let Some((_, parent)) = m.split_last() {
                let mut abs = parent.to_vec();
                abs.push(p[0].clone());
                targets.push(abs);
            }
        }
        for t in targets {
            let common = m.iter().zip(&t).take_while(|(a, b)| a == b).count();
            if common < m.len() && common < t.len() {
                let (from, to) = (m[..=common].to_vec(), t[..=common].to_vec());
                if from != to && modules.contains_key(&to) {
                    edges.insert((from, to));
                }
            }
        }
    }
    edges
}

fn reaches(edges: &BTreeSet<(ModPath, ModPath)>, from: &ModPath, to: &ModPath) -> bool {
    let mut seen = BTreeSet::new();
    let mut stack = vec![from.clone()];
    while let Some(m) = stack.pop() {
        if &m == to {
            return true;
        }
        for (a, b) in edges {
            if a == &m && seen.insert(b.clone()) {
                stack.push(b.clone());
            }
        }
    }
    false
}

fn crate_sources() -> Vec<(String, PathBuf, BTreeMap<ModPath, String>)> {
    let mut crates: Vec<_> = fs::read_dir(crates_dir())
        .expect("crates/")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.join("src").is_dir())
        .collect();
    crates.sort();
    crates
        .into_iter()
        .map(|dir| {
            let src = dir.join("src");
            let mut files = Vec::new();
            rust_files(&src, &mut files);
            let modules = files
                .iter()
                .map(|f| {
                    let text = fs::read_to_string(f).expect("readable source");
                    (module_of(&src, f), text)
                })
                .collect();
            let name = dir
                .file_name()
                .expect("name")
                .to_string_lossy()
                .into_owned();
            (name, src, modules)
        })
        .collect()
}

#[test]
fn no_module_imports_a_sibling_that_imports_it_back() {
    let mut circles = Vec::new();
    let mut edge_count = 0;
    for (name, _, modules) in crate_sources() {
        let edges = sibling_edges(&modules);
        edge_count += edges.len();
        for (a, b) in &edges {
            if reaches(&edges, b, a) {
                circles.push(format!("{name}: {} -> {}", a.join("::"), b.join("::")));
            }
        }
    }
    // The reading must see the imports at all for its silence to mean anything.
    assert!(
        edge_count > 50,
        "only {edge_count} imports between modules read"
    );
    assert!(
        circles.is_empty(),
        "imports round a circle:\n{}",
        circles.join("\n")
    );
}

#[test]
fn the_reading_finds_a_circle_when_there_is_one() {
    let modules: BTreeMap<ModPath, String> = [
        (vec![], String::new()),
        (vec!["a".into()], "use crate::b::Thing;\n".into()),
        (vec!["b".into()], "// crate::a is only named here\n".into()),
        (
            vec!["b".into(), "inner".into()],
            "use crate::a::Other;\n".into(),
        ),
        (vec!["c".into()], "use super::a::X; // crate::b\n".into()),
    ]
    .into_iter()
    .collect();
    let edges = sibling_edges(&modules);
    let a = vec!["a".to_string()];
    let b = vec!["b".to_string()];
    let c = vec!["c".to_string()];
    assert!(edges.contains(&(a.clone(), b.clone())));
    assert!(
        edges.contains(&(b.clone(), a.clone())),
        "a child's import is its parent's"
    );
    assert!(edges.contains(&(c.clone(), a.clone())));
    assert!(
        !edges.contains(&(c.clone(), b.clone())),
        "a comment is no import"
    );
    assert!(reaches(&edges, &b, &a) && !reaches(&edges, &a, &c));
}

#[test]
fn no_source_file_does_several_jobs() {
    let mut long = Vec::new();
    for (name, src, modules) in crate_sources() {
        for (m, text) in &modules {
            let lines = text
                .split("#[cfg(test)]\nmod tests")
                .next()
                .unwrap_or(text)
                .lines()
                .count();
            if lines > MAX_LINES {
                long.push(format!(
                    "{name} {} ({}): {lines} lines",
                    m.join("::"),
                    src.display()
                ));
            }
        }
    }
    assert!(
        long.is_empty(),
        "files past {MAX_LINES} lines:\n{}",
        long.join("\n")
    );
}
