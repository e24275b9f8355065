//! `hexa-mpc sweep`: run a Monte Carlo sweep (or one shard of it), or merge shards.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use hexa_sim::sweep::{self, Aggregate, RunRecord, MAX_RUNS, RUN_COLUMNS};
use serde::{Deserialize, Serialize};

use crate::commands::progress_bar;
use crate::output::{self, Staged};

#[derive(Args)]
#[command(
    after_help = "Run i draws from a generator seeded by ([sweep] seed, i) alone, so shards of the same sweep \
(--shard 1/4 .. 4/4, e.g. from a Slurm array job) merge into the aggregate one machine would give."
)]
pub struct SweepArgs {
    /// Problem file (TOML) with an optional [sweep] table.
    #[arg(required_unless_present = "merge", conflicts_with = "merge")]
    problem: Option<PathBuf>,
    /// Number of runs in the whole sweep.
    #[arg(long, required_unless_present = "merge")]
    runs: Option<usize>,
    /// Threads [default: all cores].
    #[arg(long)]
    jobs: Option<usize>,
    /// Fly every run with this controller instead of the file's (its output directory
    /// defaults to out/<name>/sweep-<controller>).
    #[arg(long, value_enum, conflicts_with = "merge")]
    controller: Option<hexa_control::ControllerKind>,
    /// Run only shard i of n (1-based), e.g. 2/4 [default: from SLURM_ARRAY_TASK_ID,
    /// SLURM_ARRAY_TASK_MIN and SLURM_ARRAY_TASK_COUNT in a Slurm array job, else 1/1].
    #[arg(long, value_parser = parse_shard)]
    shard: Option<(usize, usize)>,
    /// Skip the sweep (shard) if its output directory already holds its complete output.
    #[arg(long, conflicts_with = "merge")]
    resume: bool,
    /// Output directory [default: out/<name>/sweep, or .../sweep-shard-i-of-n].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Merge the shard directories given into one aggregate.
    #[arg(long, num_args = 1.., value_name = "DIR")]
    merge: Option<Vec<PathBuf>>,
    #[arg(long)]
    quiet: bool,
    /// Write over an output directory that holds another problem file's results.
    #[arg(long, conflicts_with = "merge")]
    force: bool,
    /// Exit 0 even when runs diverged (by default a sweep with a diverged run exits 3,
    /// after writing its outputs).
    #[arg(long, conflicts_with = "merge")]
    allow_divergence: bool,
}

fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let (i, n) = s
        .split_once('/')
        .ok_or_else(|| format!("{s:?}: give i/n, e.g. 2/4"))?;
    let i: usize = i
        .trim()
        .parse()
        .map_err(|_| format!("{s:?}: i is not a whole number"))?;
    let n: usize = n
        .trim()
        .parse()
        .map_err(|_| format!("{s:?}: n is not a whole number"))?;
    if n == 0 || i == 0 || i > n {
        return Err(format!("{s:?}: need 1 <= i <= n"));
    }
    Ok((i, n))
}

/// The shard of a Slurm array task: task ids `SLURM_ARRAY_TASK_MIN` .. (min + count − 1)
/// are shards 1 .. count; `None` outside an array job.
fn slurm_shard(var: impl Fn(&str) -> Option<String>) -> Result<Option<(usize, usize)>> {
    let (Some(id), Some(count)) = (var("SLURM_ARRAY_TASK_ID"), var("SLURM_ARRAY_TASK_COUNT"))
    else {
        return Ok(None);
    };
    let min = var("SLURM_ARRAY_TASK_MIN").unwrap_or_else(|| "0".into());
    let num = |name: &str, v: &str| -> Result<usize> {
        v.trim()
            .parse()
            .with_context(|| format!("{name}={v:?}: not a whole number"))
    };
    let (id, count, min) = (
        num("SLURM_ARRAY_TASK_ID", &id)?,
        num("SLURM_ARRAY_TASK_COUNT", &count)?,
        num("SLURM_ARRAY_TASK_MIN", &min)?,
    );
    if count == 0 || id < min || id - min >= count {
        bail!(
            "SLURM_ARRAY_TASK_ID={id} with SLURM_ARRAY_TASK_MIN={min}, SLURM_ARRAY_TASK_COUNT={count}: the task is not one of the array's (give --shard)"
        );
    }
    Ok(Some((id - min + 1, count)))
}

/// Whether `dir` holds the complete output of this shard of this sweep: its `shard.json`
/// says so and its `runs.csv` has every run of the shard.
fn complete(dir: &Path, problem: &str, runs: usize, shard: (usize, usize)) -> bool {
    let info: Option<ShardInfo> = std::fs::read_to_string(dir.join("shard.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let Some(info) = info else { return false };
    if info.problem != problem || info.runs_requested != runs || info.shard != shard {
        return false;
    }
    let want = sweep::shard_indices(runs, shard);
    let Ok(csv) = std::fs::read_to_string(dir.join("runs.csv")) else {
        return false;
    };
    let mut lines = csv.lines();
    if lines.next() != Some(RUN_COLUMNS.join(",").as_str()) {
        return false;
    }
    let got: Option<Vec<usize>> = lines
        .map(|l| RunRecord::parse_csv_row(l).ok().map(|r| r.index))
        .collect();
    got == Some(want)
}

/// What a sweep directory says about itself (`shard.json`), for merging.
#[derive(Serialize, Deserialize)]
struct ShardInfo {
    problem: String,
    runs_requested: usize,
    shard: (usize, usize),
    control_period_s: f64,
    wall_s: f64,
}

fn runs_csv(rows: &[RunRecord]) -> String {
    let mut s = RUN_COLUMNS.join(",");
    s.push('\n');
    for r in rows {
        s.push_str(&r.csv_row());
        s.push('\n');
    }
    s
}

fn write(
    dir: &Path,
    info: &ShardInfo,
    rows: &[RunRecord],
    agg: &Aggregate,
    marker: Option<Staged>,
) -> Result<Vec<PathBuf>> {
    output::prepare_dir(dir)?;
    let mut staged = vec![
        Staged::write(dir, "runs.csv", runs_csv(rows).as_bytes())?,
        Staged::write(
            dir,
            "sweep.json",
            (serde_json::to_string_pretty(agg)? + "\n").as_bytes(),
        )?,
        Staged::write(
            dir,
            "shard.json",
            (serde_json::to_string_pretty(info)? + "\n").as_bytes(),
        )?,
    ];
    staged.extend(marker);
    let mut files = output::commit_all(staged)?;
    files.retain(|f| !f.ends_with(output::SOURCE));
    Ok(files)
}

/// What a sweep writes that a sweep of another problem file must not replace unasked.
const SWEEP_OUTPUTS: [&str; 3] = ["runs.csv", "sweep.json", "shard.json"];

fn print(agg: &Aggregate, wall_s: f64, files: &[PathBuf]) {
    let r = &agg.rms_position_error_m;
    println!(
        "{}: {} runs, {:.0} s simulated",
        agg.problem, agg.runs, agg.simulated_s
    );
    println!(
        "  RMS position error over runs: p50 {:.4} m, p90 {:.4} m, p99 {:.4} m, max {:.4} m",
        r.p50, r.p90, r.p99, r.max
    );
    println!(
        "  diverged {:.1} % of runs; runs with a QP failure {:.1} % ({} failures in all)",
        100.0 * agg.divergence_rate,
        100.0 * agg.qp_failure_rate,
        agg.qp_failures_total
    );
    if let Some(d) = agg.divergence_rate_with_rotor_failure {
        println!(
            "  {} runs lost a rotor; {:.1} % of those diverged",
            agg.runs_with_rotor_failure,
            100.0 * d
        );
    }
    println!(
        "  per-run median solve time: p50 {:.0} µs, p99 {:.0} µs",
        agg.solve_us_p50.p50, agg.solve_us_p50.p99
    );
    if wall_s > 0.0 {
        println!(
            "  wall {wall_s:.1} s: {:.1} simulated s per wall s",
            agg.simulated_s / wall_s
        );
    }
    if let Some(f) = files.first() {
        println!(
            "  wrote {}/: runs.csv, sweep.json, shard.json",
            f.parent().unwrap_or(Path::new(".")).display()
        );
    }
}

pub fn sweep(a: &SweepArgs) -> Result<()> {
    if let Some(dirs) = &a.merge {
        return merge(dirs, a.out.as_deref(), a.quiet);
    }
    let path = a
        .problem
        .as_deref()
        .expect("clap requires it without --merge");
    // Another rotor count's [sweep] table is refused at its line; without one, here.
    let (any, settings) = hexa_sim::sweep::load_any(path).map_err(anyhow::Error::from)?;
    let problem = match any {
        hexa_sim::AnyProblem::Six(problem) => problem,
        other => {
            let n = other.rotor_count();
            anyhow::bail!(
                "{}: sweeps fly six-rotor vehicles: this one has {n} (track and bench fly it)",
                path.display()
            );
        }
    };
    let mut sw = hexa_sim::sweep::Sweep { problem, settings };
    if let Some(c) = a.controller {
        sw.problem = sw
            .problem
            .with_controller_kind(c)
            .map_err(|e| anyhow::anyhow!("--controller {}: {}", c.name(), e.reason))?;
    }
    let p = &sw.problem;
    let runs = a.runs.expect("clap requires it without --merge");
    if runs == 0 || runs > MAX_RUNS {
        bail!("--runs {runs}: must be between 1 and {MAX_RUNS}");
    }
    let jobs = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if jobs == 0 || jobs > 1024 {
        bail!("--jobs {jobs}: must be between 1 and 1024");
    }
    let shard = match a.shard {
        Some(s) => s,
        None => slurm_shard(|k| std::env::var(k).ok())?.unwrap_or((1, 1)),
    };
    let indices = sweep::shard_indices(runs, shard);
    let dir = a.out.clone().unwrap_or_else(|| {
        let base = PathBuf::from("out").join(p.name());
        let stem = a
            .controller
            .map_or_else(|| "sweep".to_string(), |c| format!("sweep-{}", c.name()));
        if shard == (1, 1) {
            base.join(&stem)
        } else {
            base.join(format!("{stem}-shard-{}-of-{}", shard.0, shard.1))
        }
    });
    if a.resume && complete(&dir, p.name(), runs, shard) {
        if !a.quiet {
            println!(
                "{}: shard {}/{} already complete in {}/ (--resume): nothing to do",
                p.name(),
                shard.0,
                shard.1,
                dir.display()
            );
        }
        return Ok(());
    }
    let marker = output::claim_dir(&dir, path, a.force, &SWEEP_OUTPUTS)?;
    let bar = progress_bar(indices.len(), "runs", a.quiet);
    let start = std::time::Instant::now();
    let rows = sw
        .fly_all(&indices, jobs, &|| bar.inc(1))
        .map_err(|e| anyhow::anyhow!("--jobs {jobs}: {e}"))?;
    bar.finish_and_clear();
    let wall_s = start.elapsed().as_secs_f64();
    let period = 1.0 / p.scenario().control_rate();
    let agg = sweep::aggregate(p.name(), &rows, period);
    let info = ShardInfo {
        problem: p.name().to_string(),
        runs_requested: runs,
        shard,
        control_period_s: period,
        wall_s,
    };
    let files = write(&dir, &info, &rows, &agg, Some(marker))?;
    if !a.quiet {
        print(&agg, wall_s, &files);
    }
    let diverged = rows.iter().filter(|r| r.diverged).count();
    if diverged > 0 && !a.allow_divergence {
        return Err(output::Diverged(format!(
            "{}: {diverged} of {} runs diverged (outputs written to {}/; exit status {}; --allow-divergence exits 0)",
            p.name(),
            rows.len(),
            dir.display(),
            output::DIVERGED_EXIT
        ))
        .into());
    }
    Ok(())
}

fn merge(dirs: &[PathBuf], out: Option<&Path>, quiet: bool) -> Result<()> {
    let mut rows: Vec<RunRecord> = Vec::new();
    let mut first: Option<ShardInfo> = None;
    for d in dirs {
        let info_path = d.join("shard.json");
        let text = std::fs::read_to_string(&info_path)
            .with_context(|| format!("--merge {}: cannot read shard.json", d.display()))?;
        let info: ShardInfo = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a sweep's shard.json", info_path.display()))?;
        if let Some(f) = &first {
            if f.problem != info.problem
                || f.runs_requested != info.runs_requested
                || f.control_period_s != info.control_period_s
            {
                bail!(
                    "--merge {}: shard of {} with {} runs, but {} is of {} with {} runs",
                    d.display(),
                    info.problem,
                    info.runs_requested,
                    dirs[0].display(),
                    f.problem,
                    f.runs_requested
                );
            }
        }
        let csv_path = d.join("runs.csv");
        let csv = std::fs::read_to_string(&csv_path)
            .with_context(|| format!("--merge {}: cannot read runs.csv", d.display()))?;
        let mut lines = csv.lines();
        if lines.next() != Some(RUN_COLUMNS.join(",").as_str()) {
            bail!(
                "{}:1: header is not a hexa-mpc runs.csv header",
                csv_path.display()
            );
        }
        for (n, line) in lines.enumerate() {
            rows.push(
                RunRecord::parse_csv_row(line)
                    .map_err(|e| anyhow::anyhow!("{}:{}: {e}", csv_path.display(), n + 2))?,
            );
        }
        first.get_or_insert(info);
    }
    let info = first.expect("clap gives at least one directory");
    let rows = sweep::join_rows(rows)
        .map_err(|k| anyhow::anyhow!("--merge: run {k} appears in more than one shard"))?;
    let missing = info.runs_requested - rows.len().min(info.runs_requested);
    if rows.len() != info.runs_requested || rows.iter().enumerate().any(|(k, r)| r.index != k) {
        bail!(
            "--merge: {} of {} runs present ({missing} missing): give every shard",
            rows.len(),
            info.runs_requested
        );
    }
    let agg = sweep::aggregate(&info.problem, &rows, info.control_period_s);
    let dir = out.map_or_else(
        || {
            PathBuf::from("out")
                .join(&info.problem)
                .join("sweep-merged")
        },
        Path::to_path_buf,
    );
    let merged = ShardInfo {
        shard: (1, 1),
        wall_s: 0.0,
        ..info
    };
    let files = write(&dir, &merged, &rows, &agg, None)?;
    if !quiet {
        print(&agg, 0.0, &files);
    }
    Ok(())
}
