//! The C and C++ examples (examples/c/) built with the system's `cc` and `c++` against
//! the static library this test build made, flown on the figure-8, and compared with the
//! Rust loop (`hexa_sim`'s `Simulation`, which `track` flies): the same commands, bit for
//! bit, at every one of the 1200 control steps.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The repository's root.
fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The static library cargo built for this test: beside the test's executable, in the
/// profile's `deps` (wherever `CARGO_TARGET_DIR` puts it).
fn static_library() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let deps = exe.parent().unwrap();
    let lib = deps.join("libhexa_capi.a");
    assert!(
        lib.exists(),
        "{} not found: the crate's staticlib is built with its tests",
        lib.display()
    );
    lib
}

/// Compiles `source` with `compiler` into the test's scratch directory.
fn build(compiler: &str, std: &str, source: &str, name: &str) -> PathBuf {
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let status = Command::new(compiler)
        .arg(std)
        .args(["-O2", "-Wall", "-Wextra", "-Werror"])
        .arg("-I")
        .arg(root().join("crates/hexa-capi/include"))
        .arg(root().join("examples/c").join(source))
        .arg(static_library())
        // What rustc says a static library of this crate needs (--print native-static-libs).
        .args([
            "-lgcc_s",
            "-lutil",
            "-lrt",
            "-lpthread",
            "-lm",
            "-ldl",
            "-lc",
            "-o",
        ])
        .arg(&out)
        .status()
        .unwrap_or_else(|e| panic!("{compiler} could not be run: {e}"));
    assert!(status.success(), "{compiler} {source} failed");
    out
}

/// The commands a program printed (`k t T1..T6` per line).
fn commands_of(program: &Path) -> Vec<[f64; 6]> {
    let out = Command::new(program)
        .arg("problems/figure8.toml")
        .current_dir(root())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{} failed: {}",
        program.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .enumerate()
        .map(|(k, line)| {
            let v: Vec<f64> = line.split(' ').map(|f| f.parse().unwrap()).collect();
            assert_eq!(v.len(), 8, "line {k}: {line}");
            assert_eq!(v[0] as usize, k);
            [v[2], v[3], v[4], v[5], v[6], v[7]]
        })
        .collect()
}

/// The commands `track` flies on the figure-8: the problem's own loop.
fn rust_commands() -> Vec<[f64; 6]> {
    let problem = hexa_sim::load(&root().join("problems/figure8.toml")).unwrap();
    let run = problem.run(&mut |_, _| {}).unwrap();
    assert!(!run.summary.diverged);
    run.rows.iter().map(|row| row.thrusts.into()).collect()
}

fn assert_same_bits(what: &str, got: &[[f64; 6]], want: &[[f64; 6]]) {
    assert_eq!(got.len(), want.len(), "{what}: steps");
    assert_eq!(got.len(), 1200);
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        for i in 0..6 {
            assert!(
                g[i].to_bits() == w[i].to_bits(),
                "{what}: step {k}, rotor {}: {} against Rust's {}",
                i + 1,
                g[i],
                w[i]
            );
        }
    }
}

#[test]
fn the_c_and_cpp_examples_fly_the_rust_loops_commands_bit_for_bit() {
    let want = rust_commands();
    let c = build("cc", "-std=c99", "figure8.c", "figure8_c");
    assert_same_bits("C", &commands_of(&c), &want);
    let cpp = build("c++", "-std=c++17", "figure8.cpp", "figure8_cpp");
    assert_same_bits("C++", &commands_of(&cpp), &want);
}
