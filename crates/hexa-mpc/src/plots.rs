//! SVG plots of a run: the path against the reference, position error, attitude, the
//! rotor thrusts with their limits, and solve time per step.

use std::path::Path;

use anyhow::{Context, Result};
use hexa_sim::LogRow;

use crate::output::Staged;
use plotters::prelude::*;

const COLORS: [RGBColor; 12] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
    RGBColor(57, 59, 121),
    RGBColor(99, 121, 57),
];

struct Series<'a> {
    name: &'a str,
    points: Vec<(f64, f64)>,
    dashed: bool,
}

fn bounds(series: &[Series], extra_y: &[f64]) -> (f64, f64, f64, f64) {
    let mut b = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for s in series {
        for &(x, y) in &s.points {
            if x.is_finite() && y.is_finite() {
                b = (b.0.min(x), b.1.max(x), b.2.min(y), b.3.max(y));
            }
        }
    }
    for &y in extra_y {
        b = (b.0, b.1, b.2.min(y), b.3.max(y));
    }
    if !b.0.is_finite() {
        return (0.0, 1.0, 0.0, 1.0);
    }
    let pad = |lo: f64, hi: f64| {
        let d = if hi > lo {
            0.05 * (hi - lo)
        } else {
            0.5 * lo.abs().max(1e-3)
        };
        (lo - d, hi + d)
    };
    let (x0, x1) = pad(b.0, b.1);
    let (y0, y1) = pad(b.2, b.3);
    (x0, x1, y0, y1)
}

fn chart(
    path: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
    hlines: &[(f64, &str)],
    equal_axes: bool,
) -> Result<()> {
    let root = SVGBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let (mut x0, mut x1, mut y0, mut y1) =
        bounds(series, &hlines.iter().map(|h| h.0).collect::<Vec<_>>());
    if equal_axes {
        // Same metres per pixel on both axes, so a figure-8 looks like one.
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let half = ((x1 - x0) / 800.0).max((y1 - y0) / 460.0) / 2.0;
        (x0, x1, y0, y1) = (
            cx - 800.0 * half,
            cx + 800.0 * half,
            cy - 460.0 * half,
            cy + 460.0 * half,
        );
    }
    let mut ch = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    ch.configure_mesh()
        .x_desc(xlabel)
        .y_desc(ylabel)
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    for (i, s) in series.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        let style = ShapeStyle::from(&color).stroke_width(2);
        let pts = s
            .points
            .iter()
            .copied()
            .filter(|p| p.0.is_finite() && p.1.is_finite());
        if s.dashed {
            ch.draw_series(DashedLineSeries::new(pts, 6, 4, style))?
                .label(s.name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        } else {
            ch.draw_series(LineSeries::new(pts, style))?
                .label(s.name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
    }
    for &(y, name) in hlines {
        let style = ShapeStyle::from(&BLACK.mix(0.6)).stroke_width(1);
        ch.draw_series(DashedLineSeries::new([(x0, y), (x1, y)], 4, 4, style))?
            .label(name)
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.6)));
    }
    ch.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;
    root.present()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// One panel of a band chart: a solid line, an optional dashed one, and a ±3σ band
/// (dashed grey) about `centre`.
struct Panel<'a> {
    name: &'a str,
    line: Vec<(f64, f64)>,
    other: Option<Vec<(f64, f64)>>,
    centre: Vec<(f64, f64)>,
    sigma: Vec<(f64, f64)>,
}

/// Panels stacked in a grid of `cols` columns, each with its own axes.
fn band_chart(path: &Path, title: &str, ylabel: &str, panels: &[Panel], cols: usize) -> Result<()> {
    let rows_n = panels.len().div_ceil(cols);
    let root = SVGBackend::new(path, (900, 220 * rows_n as u32 + 40)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 22))?;
    let areas = root.split_evenly((rows_n, cols));
    for (area, p) in areas.iter().zip(panels) {
        let band = |sign: f64| -> Vec<(f64, f64)> {
            p.centre
                .iter()
                .zip(&p.sigma)
                .map(|(c, s)| (c.0, c.1 + sign * 3.0 * s.1))
                .collect()
        };
        let (up, down) = (band(1.0), band(-1.0));
        let mut all = vec![
            Series {
                name: "",
                points: p.line.clone(),
                dashed: false,
            },
            Series {
                name: "",
                points: up.clone(),
                dashed: false,
            },
            Series {
                name: "",
                points: down.clone(),
                dashed: false,
            },
        ];
        if let Some(o) = &p.other {
            all.push(Series {
                name: "",
                points: o.clone(),
                dashed: false,
            });
        }
        let (x0, x1, y0, y1) = bounds(&all, &[]);
        let mut ch = ChartBuilder::on(area)
            .caption(p.name, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(64)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        ch.configure_mesh()
            .x_desc("t (s)")
            .y_desc(ylabel)
            .light_line_style(WHITE.mix(0.0))
            .draw()?;
        let grey = ShapeStyle::from(&BLACK.mix(0.45)).stroke_width(1);
        let finite = |v: &Vec<(f64, f64)>| {
            v.iter()
                .copied()
                .filter(|q| q.0.is_finite() && q.1.is_finite())
                .collect::<Vec<_>>()
        };
        ch.draw_series(DashedLineSeries::new(finite(&up), 4, 3, grey))?;
        ch.draw_series(DashedLineSeries::new(finite(&down), 4, 3, grey))?;
        ch.draw_series(LineSeries::new(
            finite(&p.line),
            ShapeStyle::from(&COLORS[0]).stroke_width(2),
        ))?;
        if let Some(o) = &p.other {
            ch.draw_series(DashedLineSeries::new(
                finite(o),
                6,
                4,
                ShapeStyle::from(&COLORS[1]).stroke_width(2),
            ))?;
        }
    }
    root.present()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// The estimator's plots: position and attitude errors of the state flown on with the
/// fused estimate's ±3σ, and the disturbance estimate against the plant's equivalent
/// force and moment with its ±3σ.
fn estimation_charts<const ROTORS: usize>(
    file: &mut dyn FnMut(&str) -> std::path::PathBuf,
    rows: &[LogRow<ROTORS>],
) -> Result<()> {
    let est: Vec<(f64, hexa_sim::EstimateRow)> = rows
        .iter()
        .filter_map(|r| r.estimate.map(|e| (r.t, e)))
        .collect();
    if est.is_empty() {
        return Ok(());
    }
    let truth = |i: usize| -> Vec<(f64, f64)> {
        rows.iter()
            .filter(|r| r.estimate.is_some())
            .map(|r| (r.t, r.x[i]))
            .collect()
    };
    let errors = |names: [&'static str; 3], first: usize, sig: usize| -> Vec<Panel<'static>> {
        (0..3)
            .map(|k| {
                let tr = truth(first + k);
                let line = est
                    .iter()
                    .zip(&tr)
                    .map(|((t, e), (_, x))| {
                        let d = e.x[first + k] - x;
                        (
                            *t,
                            if first + k == hexa_model::layout::PSI {
                                hexa_model::wrap_angle(d)
                            } else {
                                d
                            },
                        )
                    })
                    .collect();
                Panel {
                    name: names[k],
                    line,
                    other: None,
                    centre: est.iter().map(|(t, _)| (*t, 0.0)).collect(),
                    sigma: est.iter().map(|(t, e)| (*t, e.sigma[sig + k])).collect(),
                }
            })
            .collect()
    };
    band_chart(
        &file("estimation_position.svg"),
        "Position estimate − truth, with the filter's ±3σ",
        "error (m)",
        &errors(["x", "y", "z"], 0, 0),
        1,
    )?;
    band_chart(
        &file("estimation_attitude.svg"),
        "Attitude estimate − truth, with the filter's ±3σ",
        "error (rad)",
        &errors(["phi", "theta", "psi"], hexa_model::layout::PHI, 3),
        1,
    )?;
    let names = [
        "Fx (N)", "Fy (N)", "Fz (N)", "Mx (N m)", "My (N m)", "Mz (N m)",
    ];
    let dist: Vec<Panel> = (0..6)
        .map(|k| Panel {
            name: names[k],
            line: est.iter().map(|(t, e)| (*t, e.disturbance[k])).collect(),
            other: Some(
                est.iter()
                    .map(|(t, e)| (*t, e.disturbance_truth[k]))
                    .collect(),
            ),
            centre: est.iter().map(|(t, e)| (*t, e.disturbance[k])).collect(),
            sigma: est
                .iter()
                .map(|(t, e)| (*t, e.disturbance_sigma[k]))
                .collect(),
        })
        .collect();
    band_chart(
        &file("estimation_disturbance.svg"),
        "Body force and moment: estimate (solid, ±3σ) and the plant's equivalent (dashed)",
        "",
        &dist,
        2,
    )
}

/// The size of the position error on a logarithmic axis, so that the settled error
/// (tenths of a millimetre) shows beside the catch-up from the start (decimetres).
fn log_error_chart(path: &Path, points: &[(f64, f64)]) -> Result<()> {
    let root = SVGBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    // An exact zero (the first step, started where the reference starts) has no place on
    // a log axis: left out.
    let floor = 1e-9;
    let pts: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|p| p.0.is_finite() && p.1.is_finite() && p.1 > 0.0)
        .collect();
    let (t0, t1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |b, p| {
        (b.0.min(p.0), b.1.max(p.0))
    });
    let (t0, t1) = if t1 > t0 { (t0, t1) } else { (0.0, 1.0) };
    let hi = pts.iter().map(|p| p.1).fold(floor * 10.0, f64::max) * 2.0;
    let lo = pts.iter().map(|p| p.1).fold(hi / 10.0, f64::min) / 2.0;
    let mut ch = ChartBuilder::on(&root)
        .caption("Position error |e| (log scale)", ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(72)
        .build_cartesian_2d(t0..t1, (lo..hi).log_scale())?;
    ch.configure_mesh()
        .x_desc("t (s)")
        .y_desc("|e| (m)")
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    let style = ShapeStyle::from(&COLORS[0]).stroke_width(2);
    ch.draw_series(LineSeries::new(pts, style))?;
    root.present()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

fn col<const ROTORS: usize>(
    rows: &[LogRow<ROTORS>],
    f: impl Fn(&LogRow<ROTORS>) -> f64,
) -> Vec<(f64, f64)> {
    rows.iter().map(|r| (r.t, f(r))).collect()
}

/// Writes the plots into `dir` (through temporary names the caller renames) and returns
/// `(temporary, final)` path pairs.
pub fn write_all<const ROTORS: usize>(
    dir: &Path,
    rows: &[LogRow<ROTORS>],
    t_min: f64,
    t_max: f64,
    with_solver: bool,
) -> Result<Vec<Staged>> {
    // Staged before drawing: a chart that fails leaves no temporary behind.
    let mut out = Vec::new();
    let mut file = |name: &str| {
        let tmp = dir.join(format!(".{name}.tmp.svg"));
        out.push(Staged::from_paths(tmp.clone(), dir.join(name)));
        tmp
    };
    let s = |name, points, dashed| Series {
        name,
        points,
        dashed,
    };
    chart(
        &file("path.svg"),
        "Path in the x-y plane",
        "x (m)",
        "y (m)",
        &[
            s(
                "reference",
                rows.iter()
                    .map(|r| (r.reference[0], r.reference[1]))
                    .collect(),
                true,
            ),
            s(
                "flown",
                rows.iter().map(|r| (r.x[0], r.x[1])).collect(),
                false,
            ),
        ],
        &[],
        true,
    )?;
    let err = |r: &LogRow<ROTORS>, i: usize| r.x[i] - r.reference[i];
    chart(
        &file("position_error.svg"),
        "Position error",
        "t (s)",
        "error (m)",
        &[
            s("x", col(rows, |r| err(r, 0)), false),
            s("y", col(rows, |r| err(r, 1)), false),
            s("z", col(rows, |r| err(r, 2)), false),
            s(
                "|e|",
                col(rows, |r| {
                    (err(r, 0).powi(2) + err(r, 1).powi(2) + err(r, 2).powi(2)).sqrt()
                }),
                true,
            ),
        ],
        &[],
        false,
    )?;
    log_error_chart(
        &file("position_error_log.svg"),
        &col(rows, |r| {
            (err(r, 0).powi(2) + err(r, 1).powi(2) + err(r, 2).powi(2)).sqrt()
        }),
    )?;
    chart(
        &file("attitude.svg"),
        "Attitude",
        "t (s)",
        "angle (rad)",
        &[
            s("phi", col(rows, |r| r.x[6]), false),
            s("theta", col(rows, |r| r.x[7]), false),
            s("psi", col(rows, |r| r.x[8]), false),
            s("psi_ref", col(rows, |r| r.reference[3]), true),
        ],
        &[],
        false,
    )?;
    let thrusts: Vec<Series> = (0..ROTORS)
        .map(|i| Series {
            name: hexa_model::ROTOR_THRUST_NAMES[i],
            points: col(rows, |r| r.thrusts[i]),
            dashed: false,
        })
        .collect();
    chart(
        &file("thrusts.svg"),
        "Rotor thrusts",
        "t (s)",
        "thrust (N)",
        &thrusts,
        &[(t_min, "T_min"), (t_max, "T_max")],
        false,
    )?;
    if with_solver {
        chart(
            &file("solve_time.svg"),
            "Solve time per control step",
            "t (s)",
            "time (µs)",
            &[
                s("QP solve", col(rows, |r| r.solve_us), false),
                s("whole step", col(rows, |r| r.step_us), false),
            ],
            &[],
            false,
        )?;
    }
    estimation_charts(&mut file, rows)?;
    Ok(out)
}
