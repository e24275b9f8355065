//! `report.html` in a real browser: headless Chromium loads the page `track` wrote, and
//! the test fails on any console message, a script error, a plot that drew nothing or
//! fewer points than the run has steps, or anything the page would fetch from a network.
//!
//! The browser is `$CHROMIUM`, else `chromium`, `chromium-browser` or `google-chrome` on
//! the path. Without one the test says so and passes, unless `HEXA_REQUIRE_BROWSER` is set
//! (`.ci/run` installs Debian's `chromium` and sets it).

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn browser() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    ["chromium", "chromium-browser", "google-chrome"]
        .iter()
        .flat_map(|name| std::env::split_paths(&path).map(move |d| d.join(name)))
        .find(|p| p.is_file())
}

fn track(problem: &str, extra: &[&str], out: &Path) {
    let o = Command::new(env!("CARGO_BIN_EXE_hexa-mpc"))
        .args([
            "track",
            problem,
            "--quiet",
            "--force",
            "--out",
            out.to_str().unwrap(),
        ])
        .args(extra)
        .current_dir(root())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// The page's DOM after its script ran, and what the browser logged.
fn load(chromium: &Path, page: &Path) -> (String, String) {
    let profile = page.with_extension("profile");
    // The flags that keep Chromium off the network and out of the user's profile.
    let o = Command::new(chromium)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--enable-logging=stderr",
            "--v=0",
            "--window-size=1200,3000",
            "--virtual-time-budget=10000",
            "--dump-dom",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("file://{}", page.display()))
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&profile);
    assert!(
        o.status.success(),
        "chromium: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// The values of `attr="…"` in `dom`, in order.
fn attrs<'a>(dom: &'a str, attr: &str) -> Vec<&'a str> {
    let key = format!("{attr}=\"");
    dom.match_indices(&key)
        .filter_map(|(i, _)| {
            let rest = &dom[i + key.len()..];
            rest.find('"').map(|j| &rest[..j])
        })
        .collect()
}

fn check(chromium: &Path, dir: &Path, steps: usize, plots: usize, events: &[&str]) {
    let page = dir.join("report.html").canonicalize().unwrap();
    let html = std::fs::read_to_string(&page).unwrap();
    for fetch in [
        "src=\"http",
        "href=\"http",
        "src='http",
        "@import",
        "fetch(",
    ] {
        assert!(
            !html.contains(fetch),
            "the page would fetch something: {fetch}"
        );
    }
    let (dom, log) = load(chromium, &page);
    let console: Vec<&str> = log.lines().filter(|l| l.contains(":CONSOLE")).collect();
    assert!(console.is_empty(), "console messages: {console:#?}");
    assert!(
        attrs(&dom, "data-errors").is_empty(),
        "script errors: {:?}",
        attrs(&dom, "data-errors")
    );
    assert_eq!(
        attrs(&dom, "data-ready"),
        ["1"],
        "the script did not finish"
    );
    assert_eq!(attrs(&dom, "data-plots"), [plots.to_string().as_str()]);
    let points: Vec<usize> = attrs(&dom, "data-points")
        .iter()
        .map(|p| p.parse().unwrap())
        .collect();
    assert_eq!(points.len(), plots, "plots drawn: {points:?}");
    // Every plot draws at least one series over every step (the 3D path two); the
    // log-scale error leaves out the first step, where a run that starts at the
    // reference's start point has no error to take the logarithm of.
    for (i, &n) in points.iter().enumerate() {
        assert!(
            n + 1 >= steps,
            "plot {i} drew {n} points for {steps} steps: {points:?}"
        );
    }
    for e in events {
        assert!(dom.contains(e), "the page does not name the event {e:?}");
    }
}

#[test]
fn the_flight_report_loads_in_chromium_without_errors_and_draws_every_plot() {
    let Some(chromium) = browser() else {
        assert!(
            std::env::var_os("HEXA_REQUIRE_BROWSER").is_none(),
            "HEXA_REQUIRE_BROWSER is set and no Chromium was found"
        );
        eprintln!("no Chromium found ($CHROMIUM, chromium, chromium-browser, google-chrome): the report's browser test did not run");
        return;
    };
    let base = std::env::temp_dir().join(format!("hexa-report-{}", std::process::id()));
    // A rotor failure: the event on every time axis; 12 s at 50 Hz = 600 steps. Six
    // plots: the path, error, log error, position, attitude, thrusts.
    let failure = base.join("rotor_failure");
    track(
        "problems/rotor_failure.toml",
        &["--duration", "12"],
        &failure,
    );
    check(&chromium, &failure, 600, 6, &["rotor 3 failed"]);
    // With the EKF: the estimate and its ±3σ band is a seventh plot.
    let mocap = base.join("figure8_mocap");
    track(
        "problems/figure8_mocap.toml",
        &["--duration", "4", "--solver", "riccati"],
        &mocap,
    );
    check(&chromium, &mocap, 200, 7, &[]);
    let _ = std::fs::remove_dir_all(&base);
}
