//! The command line as a user meets it: every problem file checks and flies, outputs
//! land where promised, JSON has the documented shape, and hostile input gets one line
//! on stderr, a non-zero exit and never a panic.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_hexa-mpc")
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Runs hexa-mpc; a run that has not ended after ten minutes is a hang: killed, and the
/// test fails (a hang guard, not a speed target: the slowest command here, the sharded
/// sweep, takes seconds, so a busy machine never trips it).
fn hexa(args: &[&str]) -> Output {
    hexa_with(args, &[])
}

/// As [`hexa`], with environment variables `env` set (and the Slurm array's unset, so
/// that a test run inside a Slurm job sees only what it sets).
fn hexa_with(args: &[&str], env: &[(&str, &str)]) -> Output {
    use std::io::Read;
    use std::process::Stdio;
    let mut cmd = Command::new(exe());
    for k in [
        "SLURM_ARRAY_TASK_ID",
        "SLURM_ARRAY_TASK_MIN",
        "SLURM_ARRAY_TASK_COUNT",
    ] {
        cmd.env_remove(k);
    }
    let mut child = cmd
        .envs(env.iter().copied())
        .args(args)
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let drain = |mut r: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut v = Vec::new();
            r.read_to_end(&mut v).ok();
            v
        })
    };
    let out = drain(Box::new(child.stdout.take().unwrap()));
    let err = drain(Box::new(child.stderr.take().unwrap()));
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(600);
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        if std::time::Instant::now() > deadline {
            child.kill().ok();
            panic!("hexa-mpc {args:?} did not end within 600 s: a hang");
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    };
    Output {
        status,
        stdout: out.join().unwrap(),
        stderr: err.join().unwrap(),
    }
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hexa-cli-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn problem_files() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(root().join("problems"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

#[test]
fn every_problem_checks_ok_and_flies_briefly() {
    let out = tmpdir("all");
    for f in problem_files() {
        let path = f.to_str().unwrap();
        let o = hexa(&["check", path]);
        assert!(o.status.success(), "{path}: {}", stderr(&o));
        let said = String::from_utf8_lossy(&o.stdout);
        assert_eq!(said.lines().next(), Some("ok"), "{path}: {said}");
        assert!(said.contains("thrust-to-weight"), "{path}: {said}");
        let dir = out.join(f.file_stem().unwrap());
        let o = hexa(&[
            "track",
            path,
            "--duration",
            "0.5",
            "--out",
            dir.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{path}: {}", stderr(&o));
        for name in [
            "summary.json",
            "log.csv",
            "report.html",
            "path.svg",
            "thrusts.svg",
            "position_error.svg",
            "position_error_log.svg",
            "attitude.svg",
        ] {
            assert!(dir.join(name).is_file(), "{path}: no {name}");
        }
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap())
                .unwrap();
        for key in [
            "problem",
            "controller",
            "solver",
            "horizon",
            "steps",
            "duration_s",
            "rms_position_error_m",
            "max_position_error_m",
            "final_position_error_m",
            "rms_yaw_error_rad",
            "min_altitude_m",
            "solve_us",
            "qp_failures",
            "saturated_fraction",
            "diverged",
        ] {
            assert!(s.get(key).is_some(), "{path}: summary.json lacks {key}");
        }
        let log = std::fs::read_to_string(dir.join("log.csv")).unwrap();
        let header = log.lines().next().unwrap();
        // A thrust column per rotor, as many as `check` counted.
        let rotors: usize = said
            .split(" rotors")
            .next()
            .and_then(|s| s.rsplit('(').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("{path}: no rotor count in {said}"));
        let thrusts: Vec<String> = (1..=rotors).map(|i| format!("T{i}")).collect();
        let start = format!(
            "t,x,y,z,u,v,w,phi,theta,psi,p,q,r,x_ref,y_ref,z_ref,psi_ref,{},solve_us",
            thrusts.join(",")
        );
        assert!(header.starts_with(&start), "{header}");
        assert!(
            header.ends_with(
                ",qp_status,flown,rotors,clipped,qp_path,qp_iterations,qp_active_changes"
            ),
            "{header}"
        );
        let columns = header.split(',').count();
        for line in log.lines().skip(1) {
            assert_eq!(line.split(',').count(), columns, "{path}: {line}");
        }
        assert!(s["events"].is_array(), "{path}: summary.json lacks events");
        assert!(s["at_limit_fraction"].is_number(), "{path}");
    }
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn track_prints_a_summary_and_overrides_work() {
    let out = tmpdir("track");
    let o = hexa(&[
        "track",
        "problems/figure8.toml",
        "--duration",
        "1",
        "--controller",
        "lqr",
        "--seed",
        "5",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("figure8: lqr"), "{text}");
    assert!(text.contains("position error: rms"), "{text}");
    assert!(text.contains(out.to_str().unwrap()), "{text}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["controller"], "lqr");
    assert_eq!(s["steps"], 50);
    let o = hexa(&[
        "track",
        "problems/figure8.toml",
        "--duration",
        "0.2",
        "--horizon",
        "5",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success() && o.stdout.is_empty(), "{}", stderr(&o));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["horizon"], 5);
    // A file of the user's in the output folder is left alone.
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    assert!(hexa(&[
        "track",
        "problems/figure8.toml",
        "--duration",
        "0.1",
        "--quiet",
        "--out",
        out.to_str().unwrap()
    ])
    .status
    .success());
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "mine"
    );
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn linearize_and_lqr_print_the_documented_json() {
    let o = hexa(&[
        "linearize",
        "--state=-0.5,0,5,0,0,0,0,0,0,0,0,0",
        "--thrust",
        "6.5373,6.5373,6.5373,6.5373,6.5373,6.5373",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["f"].as_array().unwrap().len(), 12);
    assert_eq!(v["A"].as_array().unwrap().len(), 12);
    assert!(v["A"]
        .as_array()
        .unwrap()
        .iter()
        .all(|r| r.as_array().unwrap().len() == 12));
    assert!(v["B"]
        .as_array()
        .unwrap()
        .iter()
        .all(|r| r.as_array().unwrap().len() == 6));
    // Without --json: a table with the state names.
    let o = hexa(&[
        "linearize",
        "--state",
        "0,0,5,0,0,0,0,0,0,0,0,0",
        "--thrust",
        "1,1,1,1,1,1",
    ]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("theta"));
    let o = hexa(&["lqr", "--q", "1", "--r", "0.1", "--dt", "0.02", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["K"].as_array().unwrap().len(), 6);
    assert_eq!(v["P"].as_array().unwrap().len(), 12);
    let o = hexa(&["lqr", "--q", "1", "--r", "0.1"]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn bench_reports_percentiles_and_names_its_backends() {
    let o = hexa(&["bench", "--steps", "20", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["steps"], 20);
    assert_eq!(v["solver"], "clarabel");
    assert_eq!(v["horizon"], 20);
    for k in ["p50", "p90", "p99", "max"] {
        assert!(v["solve_us"][k].as_f64().unwrap() > 0.0);
        // Each step's time includes its solve's, so every order statistic does too.
        assert!(v["step_us"][k].as_f64().unwrap() >= v["solve_us"][k].as_f64().unwrap());
    }
    // The real-time split: each step is its prepare plus its feedback, so every order
    // statistic of either is at most the step's.
    let o = hexa(&["bench", "--steps", "30", "--solver", "riccati", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for k in ["p50", "p90", "p99", "max"] {
        let step = v["step_us"][k].as_f64().unwrap();
        for phase in ["prepare_us", "feedback_us"] {
            let t = v[phase][k].as_f64().unwrap();
            assert!(
                t > 0.0 && t <= step,
                "{phase} {k} = {t} against step {step}"
            );
        }
    }
    // The first step has no prediction: stage 0 is linearised again at the measurement,
    // the guess misses at most once per step; the terminal cost is updated every step.
    assert_eq!(v["relinearised_steps"], 1);
    assert_eq!(v["terminal_solves"], v["steps"]);
    assert!(v["prepared_misses"].as_u64().unwrap() <= 30);
    assert!(v["phases_p50_us"]["linearise"].as_f64().unwrap() > 0.0);
    // Inside the backend: Riccati prepares by its backward recursion and answers by a
    // forward pass where the guess holds (most steps: no iterative solve at the median).
    let ph = &v["phases_p50_us"];
    for part in ["qp_update", "qp_backward", "qp_forward"] {
        assert!(ph[part].as_f64().unwrap() > 0.0, "{part}: {ph}");
    }
    let help = String::from_utf8_lossy(&hexa(&["bench", "--help"]).stdout).into_owned();
    assert!(help.contains("clarabel") && help.contains("osqp"), "{help}");
    let dir = tmpdir("export");
    let o = hexa(&[
        "bench",
        "problems/circle.toml",
        "--steps",
        "3",
        "--horizon",
        "4",
        "--export-qp",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let qp: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("qp_00002.json")).unwrap()).unwrap();
    assert_eq!(qp["format"], "hexa-mpc-qp/1");
    assert_eq!(qp["n"], 4 * 18);
    std::fs::remove_dir_all(&dir).ok();
}

/// Writes `text` to a problem file in `dir`.
/// Four, eight and twelve rotors: `linearize` gives their model (B has a column per
/// rotor, f vanishes at the closed-form hover), `check` their hover and failures, `track`
/// flies them with as many thrust columns as rotors, and a `[sweep]` table (sweeps fly six
/// rotors) is refused in one line naming the key and its line.
#[test]
fn other_rotor_counts_are_modelled_checked_and_flown() {
    let dir = tmpdir("rotor-counts");
    let octo = file(&dir, "octo.toml", b"[vehicle]\nairframe = \"octo_x\"\n");
    let hover = format!("{0},{0},{0},{0},{0},{0},{0},{0}", 4.0 * 9.806 / 8.0);
    let o = hexa(&[
        "linearize",
        "--state=0,0,5,0,0,0,0,0,0.4,0,0,0",
        "--thrust",
        &hover,
        "--vehicle",
        &octo,
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let rows = v["B"].as_array().unwrap();
    assert!(rows.iter().all(|r| r.as_array().unwrap().len() == 8));
    let f = v["f"].as_array().unwrap();
    assert!(f.iter().all(|x| x.as_f64().unwrap().abs() < 1e-12), "{f:?}");
    // Six thrusts for eight rotors: refused by name.
    assert_one_line_error(
        &[
            "linearize",
            "--state=0,0,5,0,0,0,0,0,0,0,0,0",
            "--thrust=1,1,1,1,1,1",
            "--vehicle",
            &octo,
        ],
        &["--thrust", "expected 8"],
    );
    let o = hexa(&[
        "lqr",
        "--q",
        "1",
        "--r",
        "1",
        "--dt",
        "0.02",
        "--vehicle",
        &octo,
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["K"].as_array().unwrap().len(), 8);
    // The figure-8 without its [sweep] table, on a quadrotor with 20 N rotors.
    let figure8 = std::fs::read_to_string(root().join("problems/figure8.toml")).unwrap();
    let (flight, sweep) = figure8.split_at(figure8.find("[sweep]").unwrap());
    let quad_text = format!("{flight}\n[vehicle]\nairframe = \"quad_x\"\nt_max = 20.0\n");
    let quad = file(&dir, "quad.toml", quad_text.as_bytes());
    let o = hexa(&["check", &quad]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        out.contains("vehicle: quad_x (4 rotors), thrust-to-weight 2.04"),
        "{out}"
    );
    assert!(
        out.contains("failure of rotors 1, 2, 3, 4: holds altitude only with yaw given up"),
        "{out}"
    );
    // It flies, and logs four thrusts and four working rotors.
    let out_dir = dir.join("quad-out");
    let o = hexa(&[
        "track",
        &quad,
        "--duration",
        "1",
        "--solver",
        "riccati",
        "--quiet",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let log = std::fs::read_to_string(out_dir.join("log.csv")).unwrap();
    let header: Vec<&str> = log.lines().next().unwrap().split(',').collect();
    assert!(
        header.contains(&"T4") && !header.contains(&"T5"),
        "{header:?}"
    );
    let rotors = header.iter().position(|c| *c == "rotors").unwrap();
    let last: Vec<&str> = log.lines().last().unwrap().split(',').collect();
    assert_eq!(last[rotors], "1234");
    // Sweeps fly six rotors: a quadrotor's [sweep] table is refused at its line.
    let swept = file(
        &dir,
        "quad_sweep.toml",
        format!("{quad_text}\n{sweep}").as_bytes(),
    );
    let line = quad_text.lines().count() + 2;
    for args in [
        &["check", &swept][..],
        &["track", &swept, "--duration", "1"],
        &["sweep", &swept, "--runs", "2"],
    ] {
        assert_one_line_error(
            args,
            &[
                &format!("quad_sweep.toml:{line}: sweep"),
                "six-rotor",
                "has 4",
            ],
        );
    }
}

fn file(dir: &Path, name: &str, text: &[u8]) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_string()
}

fn assert_one_line_error(args: &[&str], words: &[&str]) {
    let o = hexa(args);
    let e = stderr(&o);
    assert!(!o.status.success(), "{args:?} succeeded");
    assert!(
        !e.contains("panicked") && !e.contains("backtrace"),
        "{args:?}: {e}"
    );
    assert_eq!(e.trim_end().lines().count(), 1, "{args:?}: {e}");
    for w in words {
        assert!(e.contains(w), "{args:?}: {e} lacks {w:?}");
    }
}

#[test]
fn hostile_input_gets_one_line_and_no_panic() {
    let d = tmpdir("hostile");
    let good = std::fs::read_to_string(root().join("problems/figure8.toml")).unwrap();
    let typo = file(
        &d,
        "typo.toml",
        good.replace("horizon = 20", "horizn = 20").as_bytes(),
    );
    let nan = file(
        &d,
        "nan.toml",
        good.replace("period = 12.0", "period = nan").as_bytes(),
    );
    let garbage = file(&d, "garbage.toml", &[0x00, 0xff, 0x13, 0x37, 0xc3, 0x28]);
    let empty = file(&d, "empty.toml", b"");
    let rotor = file(
        &d,
        "rotor.toml",
        format!("{good}\n[[events]]\nat = 1.0\nrotor_failure = 9\n").as_bytes(),
    );
    let long = file(
        &d,
        "long.toml",
        good.replace("duration = 24.0", "duration = 3000.0")
            .as_bytes(),
    );
    let huge_rotor = file(
        &d,
        "huge_rotor.toml",
        format!("{good}\n[vehicle]\nR = 1e200\n").as_bytes(),
    );
    let heavy = file(
        &d,
        "heavy.toml",
        format!(
            "{}\n[vehicle]\nm = 1.5e307\n",
            good.replace("mass_scale = [0.9, 1.1]", "mass_scale = [0.5, 10.0]")
        )
        .as_bytes(),
    );
    let sweep_out = d.join("sw").display().to_string();
    let bad_sweep = file(
        &d,
        "bad_sweep.toml",
        good.replace("mass_scale = [0.9, 1.1]", "mass_scale = [1.1, 0.9]")
            .as_bytes(),
    );
    let as_dir = d.join("a_file");
    std::fs::write(&as_dir, "x").unwrap();
    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        // Each number valid, what they give not: refused at once, naming the key (this was
        // a hang: a NaN wrench map stalled an unbounded SVD).
        (
            vec!["check", &huge_rotor],
            vec![
                "huge_rotor.toml:",
                "vehicle.R",
                "1e200",
                "floating-point range",
            ],
        ),
        (vec!["track", &huge_rotor], vec!["vehicle.R"]),
        // A sweep whose scalings take the plant out of range: refused when loaded.
        (
            vec!["sweep", &heavy, "--runs", "2", "--out", &sweep_out],
            vec!["heavy.toml:40", "sweep.mass_scale", "mass scale 10"],
        ),
        // A bad [sweep] table is refused by every command, not only by sweep.
        (
            vec!["track", &bad_sweep],
            vec!["bad_sweep.toml:40", "sweep.mass_scale"],
        ),
        (
            vec!["check", &bad_sweep],
            vec!["bad_sweep.toml:40", "sweep.mass_scale"],
        ),
        // Overrides go through the library's checks: the work limit holds on every path.
        (
            vec!["track", &long, "--horizon", "900"],
            vec!["--horizon 900", "stage-steps"],
        ),
        (
            vec!["bench", "--horizon", "1000", "--steps", "100000"],
            vec!["--steps 100000", "stage-steps"],
        ),
        (
            vec!["bench", "--steps", "1000000"],
            vec!["--steps 1000000", "limit of 3600 s"],
        ),
        (
            vec!["track", &long, "--horizon", "0"],
            vec!["--horizon 0", "between 1 and 1000"],
        ),
        (
            vec!["check", &typo],
            vec!["typo.toml:", "horizn", "unknown field"],
        ),
        (vec!["track", &typo], vec!["typo.toml:", "horizn"]),
        (vec!["check", &nan], vec!["nan.toml:", "trajectory.period"]),
        (vec!["check", &garbage], vec!["garbage.toml", "UTF-8"]),
        (vec!["check", &empty], vec!["empty.toml", "missing field"]),
        (
            vec!["check", &rotor],
            vec!["rotor.toml:", "rotor_failure", "1..6"],
        ),
        (
            vec!["check", "/no/such/file.toml"],
            vec!["/no/such/file.toml", "cannot read"],
        ),
        (
            vec![
                "track",
                "problems/figure8.toml",
                "--out",
                as_dir.to_str().unwrap(),
            ],
            vec!["not a directory"],
        ),
        (
            vec!["track", "problems/figure8.toml", "--horizon", "0"],
            vec!["--horizon"],
        ),
        (
            vec!["track", "problems/figure8.toml", "--controller", "pid"],
            vec!["pid"],
        ),
        (
            vec!["track", "problems/figure8.toml", "--duration", "-1"],
            vec!["--duration"],
        ),
        (vec!["bench", "--solver", "gurobi"], vec!["gurobi"]),
        (vec!["bench", "--steps", "0"], vec!["--steps"]),
        (
            vec!["linearize", "--state", "1,2,3", "--thrust", "1,1,1,1,1,1"],
            vec!["--state", "expected 12"],
        ),
        (
            vec![
                "linearize",
                "--state=0,0,0,0,0,0,0,nan,0,0,0,0",
                "--thrust",
                "1,1,1,1,1,1",
            ],
            vec!["finite"],
        ),
        (
            vec![
                "linearize",
                "--state=0,0,0,0,0,0,0,1.5707963267948966,0,0,0,0",
                "--thrust",
                "1,1,1,1,1,1",
            ],
            vec!["gimbal lock"],
        ),
        (
            vec!["linearize", "--state", "a,b", "--thrust", "1"],
            vec!["not a number"],
        ),
        (
            vec!["linearize", "--thrust", "1,1,1,1,1,1"],
            vec!["--state"],
        ),
        (
            vec![
                "linearize",
                "--state=0,0,0,0,0,0,0,0,0,0,0,0",
                "--thrust=1,1,1,1,1,1",
                "--vehicle",
                &typo,
            ],
            vec!["typo.toml"],
        ),
        (vec!["lqr", "--q", "1", "--r", "0"], vec!["--r", "positive"]),
        (
            vec!["lqr", "--q", "1,2", "--r", "1"],
            vec!["--q", "expected 12"],
        ),
        (
            vec!["lqr", "--q", "1", "--r", "1", "--dt", "-0.1"],
            vec!["--dt"],
        ),
        (
            vec!["lqr", "--q", "1", "--r", "1", "--vehicle", &empty],
            vec![],
        ),
        (vec!["fly"], vec!["fly"]),
    ];
    for (args, words) in cases {
        if args[0] == "lqr" && args.contains(&empty.as_str()) {
            // An empty vehicle file is the Table 1 vehicle: accepted.
            assert!(hexa(&args).status.success());
            continue;
        }
        assert_one_line_error(&args, &words);
    }
    std::fs::remove_dir_all(&d).ok();
}

/// The deterministic part of a sweep directory: runs.csv without the two measured-time
/// columns, and sweep.json without the solve-time percentiles.
fn sweep_content(dir: &Path) -> (Vec<String>, serde_json::Value) {
    let csv = std::fs::read_to_string(dir.join("runs.csv")).unwrap();
    let rows = csv
        .lines()
        .map(|l| l.rsplitn(3, ',').nth(2).unwrap().to_string())
        .collect();
    let mut agg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("sweep.json")).unwrap()).unwrap();
    let m = agg.as_object_mut().unwrap();
    m.remove("solve_us_p50");
    m.remove("solve_us_p99");
    (rows, agg)
}

#[test]
fn sharded_then_merged_sweep_equals_the_single_machine_one() {
    let d = tmpdir("sweep");
    let good = std::fs::read_to_string(root().join("problems/figure8.toml")).unwrap();
    let short = file(
        &d,
        "short.toml",
        good.replace("duration = 24.0", "duration = 1.0")
            .replace(
                "rotor_failure_time = [4.0, 20.0]",
                "rotor_failure_time = [0.2, 0.8]",
            )
            .as_bytes(),
    );
    let dir = |n: &str| d.join(n).to_str().unwrap().to_string();
    let ok = |args: &[&str]| {
        let o = hexa(args);
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    };
    ok(&[
        "sweep",
        &short,
        "--runs",
        "7",
        "--jobs",
        "2",
        "--out",
        &dir("single"),
        "--quiet",
    ]);
    for i in 1..=3 {
        ok(&[
            "sweep",
            &short,
            "--runs",
            "7",
            "--jobs",
            "1",
            "--shard",
            &format!("{i}/3"),
            "--out",
            &dir(&format!("s{i}")),
            "--quiet",
        ]);
    }
    ok(&[
        "sweep",
        "--merge",
        &dir("s1"),
        &dir("s2"),
        &dir("s3"),
        "--out",
        &dir("merged"),
        "--quiet",
    ]);
    let (single_rows, single_agg) = sweep_content(&d.join("single"));
    let (merged_rows, merged_agg) = sweep_content(&d.join("merged"));
    assert_eq!(single_rows.len(), 8); // header + 7 runs
    assert_eq!(single_rows, merged_rows);
    assert_eq!(single_agg, merged_agg);
    assert_eq!(single_agg["runs"], 7);
    // An incomplete or doubled merge is refused.
    assert_one_line_error(&["sweep", "--merge", &dir("s1"), &dir("s2")], &["missing"]);
    assert_one_line_error(
        &[
            "sweep",
            "--merge",
            &dir("s1"),
            &dir("s1"),
            &dir("s2"),
            &dir("s3"),
        ],
        &["more than one shard"],
    );
    assert_one_line_error(&["sweep", &short, "--runs", "0"], &["--runs"]);
    assert_one_line_error(
        &["sweep", &short, "--runs", "3", "--shard", "4/3"],
        &["shard"],
    );
    assert_one_line_error(&["sweep", &short, "--runs", "100000000"], &["--runs"]);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_closed_pipe_ends_quietly() {
    use std::process::Stdio;
    let mut child = Command::new(exe())
        .args([
            "linearize",
            "--state",
            "0,0,5,0,0,0,0,0,0,0,0,0",
            "--thrust",
            "1,1,1,1,1,1",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Close our end before hexa-mpc (still starting up) prints: its first write fails.
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!e.contains("panicked"), "{e}");
    // Quietly: killed by SIGPIPE as Unix tools are, or (had it printed before we closed)
    // a success; never a panic's exit code 101 or an error's 1.
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        assert!(
            o.status.signal() == Some(13) || o.status.success(),
            "{:?}: {e}",
            o.status
        );
    }
}

/// `reference` prints the flatness reference as CSV: the documented header, the run plus
/// one horizon at the control rate, and positions that move as the printed body
/// velocities rotated into E say (central differences, independent of the flatness map).
#[test]
fn reference_prints_a_consistent_csv() {
    let o = hexa(&["reference", "problems/figure8.toml"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t,x,y,z,u,v,w,phi,theta,psi,p,q,r,T1,T2,T3,T4,T5,T6"
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    // 24 s + 20 stages at 50 Hz, both ends included.
    assert_eq!(rows.len(), 24 * 50 + 20 + 1);
    let h = 0.02;
    let mut worst: f64 = 0.0;
    for k in 1..rows.len() - 1 {
        let r = &rows[k];
        assert!((r[0] - k as f64 * h).abs() < 1e-12);
        let (ph, th, ps) = (r[7], r[8], r[9]);
        let (cf, sf, ct, st, cs, ss) = (ph.cos(), ph.sin(), th.cos(), th.sin(), ps.cos(), ps.sin());
        let rot = [
            [cs * ct, cs * st * sf - ss * cf, cs * st * cf + ss * sf],
            [ss * ct, ss * st * sf + cs * cf, ss * st * cf - cs * sf],
            [-st, ct * sf, ct * cf],
        ];
        for i in 0..3 {
            let v_e: f64 = (0..3).map(|j| rot[i][j] * r[4 + j]).sum();
            let fd = (rows[k + 1][1 + i] - rows[k - 1][1 + i]) / (2.0 * h);
            worst = worst.max((fd - v_e).abs());
        }
    }
    // Central differences at 50 Hz on a 1.6 m/s figure-8: O(h² · jerk) ≈ 1e-3 m/s.
    assert!(
        worst < 2e-3,
        "position rate vs rotated velocity: {worst:e} m/s"
    );
    assert_one_line_error(
        &["reference", "problems/figure8.toml", "--rate", "0"],
        &["--rate"],
    );
    assert_one_line_error(&["reference", "problems/nope.toml"], &["nope.toml"]);
}

/// A write that fails part-way (here the rename of summary.json, onto a directory of the
/// user's) leaves no temporary behind and touches nothing of the user's.
#[test]
fn a_write_that_fails_leaves_nothing_behind() {
    let d = tmpdir("failed-write");
    std::fs::create_dir_all(d.join("summary.json").join("keep")).unwrap();
    let o = hexa(&[
        "track",
        "problems/figure8.toml",
        "--duration",
        "0.2",
        "--out",
        d.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(!o.status.success(), "succeeded");
    assert_eq!(stderr(&o).trim_end().lines().count(), 1, "{}", stderr(&o));
    let left: Vec<String> = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(left.is_empty(), "temporaries left: {left:?}");
    assert!(d.join("summary.json").join("keep").is_dir());
    std::fs::remove_dir_all(&d).ok();
}

/// In a Slurm array job, `sweep` without `--shard` runs the task's shard (task ids
/// SLURM_ARRAY_TASK_MIN .. MIN + COUNT − 1 are shards 1 .. COUNT); `--resume` skips a
/// shard whose complete output is there (its files untouched) and runs one that is not;
/// a task id outside the array is a one-line error.
#[test]
fn slurm_array_variables_choose_the_shard_and_resume_skips_finished_ones() {
    let d = tmpdir("slurm");
    let good = std::fs::read_to_string(root().join("problems/figure8.toml")).unwrap();
    let short = file(
        &d,
        "short.toml",
        good.replace("duration = 24.0", "duration = 0.5").as_bytes(),
    );
    let out = |i: usize| d.join(format!("s{i}")).to_str().unwrap().to_string();
    let task = |id: &str, resume: bool| {
        let o = out(id.parse::<usize>().unwrap() - 3);
        let mut args = vec![
            "sweep",
            short.as_str(),
            "--runs",
            "7",
            "--jobs",
            "1",
            "--out",
        ];
        args.push(&o);
        if resume {
            args.push("--resume");
        }
        let env = [
            ("SLURM_ARRAY_TASK_ID", id),
            ("SLURM_ARRAY_TASK_MIN", "4"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
        ];
        let r = hexa_with(&args, &env);
        assert!(r.status.success(), "{args:?}: {}", stderr(&r));
        String::from_utf8_lossy(&r.stdout).into_owned()
    };
    // Task 5 of the array 4..6 is shard 2/3: runs 1 and 4 of 7.
    task("5", false);
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("s2/shard.json")).unwrap()).unwrap();
    assert_eq!(info["shard"], serde_json::json!([2, 3]));
    let csv = std::fs::read_to_string(d.join("s2/runs.csv")).unwrap();
    let indices: Vec<&str> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    assert_eq!(indices, ["1", "4"]);
    // Resumed: shard 2 is complete (left untouched), shards 1 and 3 are run.
    let before = std::fs::metadata(d.join("s2/runs.csv"))
        .unwrap()
        .modified()
        .unwrap();
    for id in ["4", "5", "6"] {
        let said = task(id, true);
        assert_eq!(
            said.contains("already complete"),
            id == "5",
            "task {id}: {said}"
        );
    }
    let after = std::fs::metadata(d.join("s2/runs.csv"))
        .unwrap()
        .modified()
        .unwrap();
    assert_eq!(before, after);
    let merged = d.join("merged").to_str().unwrap().to_string();
    let o = hexa(&[
        "sweep",
        "--merge",
        &out(1),
        &out(2),
        &out(3),
        "--out",
        &merged,
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // A shard whose output is incomplete is run again by --resume.
    std::fs::write(d.join("s3/runs.csv"), csv.lines().next().unwrap()).unwrap();
    assert!(!task("6", true).contains("already complete"));
    let o = hexa_with(
        &["sweep", &short, "--runs", "7", "--out", &out(9)],
        &[
            ("SLURM_ARRAY_TASK_ID", "9"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
            ("SLURM_ARRAY_TASK_MIN", "4"),
        ],
    );
    let e = stderr(&o);
    assert!(
        !o.status.success() && e.trim_end().lines().count() == 1,
        "{e}"
    );
    assert!(e.contains("SLURM_ARRAY_TASK_ID=9"), "{e}");
    std::fs::remove_dir_all(&d).ok();
}

/// `check` knows physics: the default hexacopter's thrust-to-weight (6 × 13 N against
/// 4 kg × 9.806 m/s²: 1.99) and what each single failure leaves (1.33 × weight, every
/// moment balanced: an independent vertex enumeration in hexa-control's tests agrees); a
/// vehicle too heavy for its rotors is refused by the key, one line, non-zero exit; one
/// with little margin is warned about.
#[test]
fn check_reports_the_thrust_to_weight_and_refuses_a_vehicle_that_cannot_hover() {
    let dir = tmpdir("physics");
    let o = hexa(&["check", "problems/figure8.toml"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let said = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        said.contains("thrust-to-weight 1.99 (78.0 N of rotor thrust against 39.2 N)"),
        "{said}"
    );
    assert!(
        said.contains("failure of rotors 1, 2, 3, 4, 5, 6: holds altitude, every moment balanced (at most 1.33 x weight)"),
        "{said}"
    );
    assert!(!said.contains("warning"), "{said}");
    let text = std::fs::read_to_string(root().join("problems/figure8.toml")).unwrap();
    let heavy = dir.join("heavy.toml");
    std::fs::write(&heavy, format!("{text}\n[vehicle]\nm = 6.5\nt_max = 9.0\n")).unwrap();
    let o = hexa(&["check", heavy.to_str().unwrap()]);
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("heavy.toml: vehicle.t_max") && err.contains("cannot hover"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    let marginal = dir.join("marginal.toml");
    std::fs::write(&marginal, format!("{text}\n[vehicle]\nm = 6.0\n")).unwrap();
    let o = hexa(&["check", marginal.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let said = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        said.contains("warning: thrust-to-weight 1.33 is below 1.41"),
        "{said}"
    );
    assert!(said.contains("cannot hold altitude"), "{said}");
}

/// A copied problem file keeps its `name`, and so its default `out/<name>/`: its results
/// must not replace the original's without a word. `track` and `sweep` refuse a directory
/// holding another problem file's results (saying whose), and `--force` replaces them.
#[test]
fn results_of_another_problem_file_are_not_overwritten_unasked() {
    let dir = tmpdir("overwrite");
    let copy = dir.join("copy.toml");
    std::fs::copy(root().join("problems/step.toml"), &copy).unwrap();
    let out = dir.join("out");
    let out = out.to_str().unwrap();
    let copy = copy.to_str().unwrap();
    let track = |file: &str, extra: &[&str]| {
        let mut args = vec!["track", file, "--out", out, "--quiet", "--duration", "0.2"];
        args.extend(extra);
        hexa(&args)
    };
    let o = track("problems/step.toml", &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let before = std::fs::read(dir.join("out/summary.json")).unwrap();
    let o = track(copy, &["--seed", "7"]);
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("holds the results of") && err.contains("problems/step.toml"),
        "{err}"
    );
    assert!(err.contains("--force"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert_eq!(
        std::fs::read(dir.join("out/summary.json")).unwrap(),
        before,
        "overwritten"
    );
    // The same file again is fine; --force replaces the other's.
    let o = track("problems/step.toml", &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = track(copy, &["--seed", "7", "--force"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let after = std::fs::read_to_string(dir.join("out/.hexa-mpc-source")).unwrap();
    assert!(after.contains("copy.toml"), "{after}");
    // A sweep into a directory of track's results of another file is refused too.
    let o = hexa(&[
        "sweep",
        "problems/step.toml",
        "--runs",
        "1",
        "--out",
        out,
        "--quiet",
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("holds the results of"),
        "{}",
        stderr(&o)
    );
    // Results of ours without a marker (an unknown run) are not replaced either.
    let bare = dir.join("bare");
    std::fs::create_dir_all(&bare).unwrap();
    std::fs::write(bare.join("log.csv"), "t\n").unwrap();
    let o = hexa(&[
        "track",
        "problems/step.toml",
        "--out",
        bare.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("holds a log.csv"), "{}", stderr(&o));
}

/// A diverged flight is signalled: `track` writes its outputs and exits 3 (bad input is
/// 1, bad arguments 2), saying why on one line; a sweep with a diverged run exits 3 too,
/// and 0 with `--allow-divergence`.
#[test]
fn a_diverged_flight_exits_three_after_writing_its_outputs() {
    let dir = tmpdir("diverged");
    let out = dir.join("fig3");
    let o = hexa(&[
        "track",
        "problems/paper_fig3.toml",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.starts_with("diverged: paper_fig3: hit the ground"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    assert!(summary.contains("\"diverged\": true"), "{summary}");
    assert!(out.join("log.csv").exists());
    let sweep = dir.join("sweep");
    let sweep = sweep.to_str().unwrap();
    let sweep_fig3 = |extra: &[&str]| {
        let mut args = vec![
            "sweep",
            "problems/paper_fig3.toml",
            "--runs",
            "2",
            "--out",
            sweep,
            "--quiet",
        ];
        args.extend(extra);
        hexa(&args)
    };
    let o = sweep_fig3(&[]);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("2 of 2 runs diverged"),
        "{}",
        stderr(&o)
    );
    assert!(dir.join("sweep/runs.csv").exists());
    let o = sweep_fig3(&["--allow-divergence"]);
    assert!(o.status.success(), "{}", stderr(&o));
    // A flight that does not diverge exits 0.
    let o = hexa(&[
        "track",
        "problems/step.toml",
        "--out",
        dir.join("step").to_str().unwrap(),
        "--quiet",
        "--duration",
        "0.5",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}
