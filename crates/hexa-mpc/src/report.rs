//! `report.html`: one self-contained page of a flight (no network at view time). The
//! run's data is embedded as JSON and drawn by the page's own script on canvases: the 3D
//! path against the reference (drag to turn it), position error on linear and log axes,
//! attitude, thrusts with their limits, and with an estimator the estimate with its ±3σ
//! band; every time axis marks the events. The page records what it drew (`data-points`
//! on each plot, `data-ready` and `data-errors` on the body) so that a browser test can
//! check it.

use hexa_sim::{LogRow, Summary};
use serde_json::{json, Value};

/// Most samples a series carries into the page: a long run is thinned evenly (the first
/// and last rows kept), which a plot a few hundred pixels wide cannot tell apart.
const MAX_SAMPLES: usize = 4000;

/// The page for a run: its log rows, summary and the rotors' thrust limits.
#[must_use]
pub fn html<const ROTORS: usize>(
    rows: &[LogRow<ROTORS>],
    summary: &Summary,
    t_min: f64,
    t_max: f64,
) -> String {
    let data = data(rows, summary, t_min, t_max);
    // `</` cannot end the script element from inside a JSON string.
    let data = data.to_string().replace("</", "<\\/");
    let title = escape(&summary.problem);
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>{title}: hexa-mpc flight report</title>\n<style>{STYLE}</style>\n</head>\n\
         <body>\n<h1>{title}</h1>\n<p id=\"headline\"></p>\n<table id=\"figures\"></table>\n\
         <ul id=\"events\"></ul>\n<div id=\"plots\"></div>\n\
         <script id=\"data\" type=\"application/json\">{data}</script>\n\
         <script>{SCRIPT}</script>\n</body>\n</html>\n"
    )
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Every `stride`-th row and the last one.
fn thinned<const ROTORS: usize>(rows: &[LogRow<ROTORS>]) -> Vec<&LogRow<ROTORS>> {
    let stride = rows.len().div_ceil(MAX_SAMPLES).max(1);
    let mut out: Vec<&LogRow<ROTORS>> = rows.iter().step_by(stride).collect();
    if let Some(last) = rows.last() {
        if rows.len() > 1 && !(rows.len() - 1).is_multiple_of(stride) {
            out.push(last);
        }
    }
    out
}

/// A finite number, or JSON null (the page leaves a gap there).
fn num(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

fn data<const ROTORS: usize>(
    rows: &[LogRow<ROTORS>],
    s: &Summary,
    t_min: f64,
    t_max: f64,
) -> Value {
    let rows = thinned(rows);
    let column = |f: &dyn Fn(&LogRow<ROTORS>) -> f64| -> Vec<Value> {
        rows.iter().map(|r| num(f(r))).collect()
    };
    let state = |i: usize| column(&|r: &LogRow<ROTORS>| r.x[i]);
    let reference = |i: usize| column(&|r: &LogRow<ROTORS>| r.reference[i]);
    let error = column(&|r: &LogRow<ROTORS>| {
        ((r.x[0] - r.reference[0]).powi(2)
            + (r.x[1] - r.reference[1]).powi(2)
            + (r.x[2] - r.reference[2]).powi(2))
        .sqrt()
    });
    let thrusts: Vec<Vec<Value>> = (0..ROTORS)
        .map(|i| column(&|r: &LogRow<ROTORS>| r.thrusts[i]))
        .collect();
    let estimate = rows.first().and_then(|r| r.estimate.as_ref()).map(|_| {
        let est = |i: usize| {
            column(&|r: &LogRow<ROTORS>| r.estimate.as_ref().map_or(f64::NAN, |e| e.x[i]))
        };
        let sigma = |i: usize| {
            column(&|r: &LogRow<ROTORS>| r.estimate.as_ref().map_or(f64::NAN, |e| e.sigma[i]))
        };
        json!({
            "position": [est(0), est(1), est(2)],
            "sigma": [sigma(0), sigma(1), sigma(2)],
        })
    });
    let figures = json!([
        [
            "controller",
            match (&s.solver, s.horizon) {
                (Some(sv), Some(n)) => format!("{} ({sv}, N = {n})", s.controller),
                _ => s.controller.clone(),
            }
        ],
        [
            "control steps",
            format!("{} over {:.2} s", s.steps, s.duration_s)
        ],
        [
            "position error, RMS",
            format!("{:.4} m", s.rms_position_error_m)
        ],
        [
            "position error, RMS of the second half",
            s.rms_position_error_second_half_m
                .map_or("— (the run stopped early)".into(), |e| format!(
                    "{e:.4} m"
                ))
        ],
        [
            "position error, largest",
            format!("{:.4} m", s.max_position_error_m)
        ],
        ["yaw error, RMS", format!("{:.4} rad", s.rms_yaw_error_rad)],
        [
            "QP solve, median / p99",
            format!("{:.0} / {:.0} µs", s.solve_us.p50, s.solve_us.p99)
        ],
        ["QP failures (fallback flown)", s.qp_failures.to_string()],
        [
            "stopped at the deadline (best iterate flown)",
            s.iteration_budget
                .map_or("— (no deadline)".into(), |b| format!(
                    "{} steps (budget {b} iterations)",
                    s.deadline_exits
                ))
        ],
        [
            "steps with commands clipped",
            format!("{:.1} %", 100.0 * s.saturated_fraction)
        ],
        [
            "diverged",
            s.diverged_reason
                .as_ref()
                .map_or_else(|| "no".into(), ToString::to_string)
        ],
    ]);
    json!({
        "problem": s.problem,
        "diverged": s.diverged,
        "figures": figures,
        "events": s.events.iter().map(|e| json!({"at": e.at, "what": e.what})).collect::<Vec<_>>(),
        "t": column(&|r: &LogRow<ROTORS>| r.t),
        "position": [state(0), state(1), state(2)],
        "reference": [reference(0), reference(1), reference(2)],
        "error": error,
        "attitude": [state(6), state(7), state(8)],
        "psi_ref": reference(3),
        "thrusts": thrusts,
        "limits": [t_min, t_max],
        "estimate": estimate,
    })
}

const STYLE: &str = "
body { font: 14px/1.4 system-ui, sans-serif; margin: 1.5em auto; max-width: 1100px; color: #222; padding: 0 1em; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; }
h2 { font-size: 1.1em; margin: 1.4em 0 0.3em; }
#headline { color: #555; margin-top: 0; }
#figures { border-collapse: collapse; margin: 0.5em 0; }
#figures td { padding: 2px 12px 2px 0; }
#figures td:first-child { color: #555; }
#events { color: #a33; }
canvas { width: 100%; height: 320px; border: 1px solid #ddd; background: #fff; display: block; }
canvas.tall { height: 480px; cursor: grab; }
.note { color: #777; font-size: 0.9em; }
";

const SCRIPT: &str = r##"
"use strict";
const COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b",
  "#e377c2", "#7f7f7f", "#bcbd22", "#17becf", "#393b79", "#637939"];
const errors = [];
window.addEventListener("error", (e) => { errors.push(String(e.message)); document.body.dataset.errors = errors.join(" | "); });
const D = JSON.parse(document.getElementById("data").textContent);

function finite(v) { return typeof v === "number" && isFinite(v); }

function setup(canvas) {
  const ratio = window.devicePixelRatio || 1;
  const w = canvas.clientWidth || 800, h = canvas.clientHeight || 320;
  canvas.width = Math.round(w * ratio); canvas.height = Math.round(h * ratio);
  const g = canvas.getContext("2d");
  g.setTransform(ratio, 0, 0, ratio, 0, 0);
  g.clearRect(0, 0, w, h);
  return [g, w, h];
}

function ticks(lo, hi, n) {
  const span = hi - lo, raw = span / n, p = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 5, 10].map((m) => m * p).find((s) => s >= raw) || raw;
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-12 * span; v += step) out.push(v);
  return out;
}

function label(v) {
  if (v === 0) return "0";
  const a = Math.abs(v);
  return a >= 1e4 || a < 1e-3 ? v.toExponential(1) : String(+v.toPrecision(4));
}

// A time plot: series {name, y, color, dash}, bands {lo, hi, color}, horizontal lines
// {y, name}; the events marked. Returns the number of points drawn.
function timePlot(canvas, opt) {
  const [g, w, h] = setup(canvas);
  const t = D.t, logy = !!opt.logy;
  const fy = (v) => (logy ? (v > 0 ? Math.log10(v) : NaN) : v);
  let ylo = Infinity, yhi = -Infinity;
  const take = (v) => { const u = fy(v); if (finite(u)) { ylo = Math.min(ylo, u); yhi = Math.max(yhi, u); } };
  opt.series.forEach((s) => s.y.forEach(take));
  (opt.bands || []).forEach((b) => { b.lo.forEach(take); b.hi.forEach(take); });
  (opt.lines || []).forEach((l) => take(l.y));
  if (!finite(ylo)) { ylo = 0; yhi = 1; }
  if (yhi - ylo < 1e-12) { ylo -= 0.5; yhi += 0.5; }
  const pad = 0.05 * (yhi - ylo); ylo -= pad; yhi += pad;
  const t0 = t[0], t1 = t[t.length - 1] > t0 ? t[t.length - 1] : t0 + 1;
  const L = 64, R = 12, T = 24, B = 34;
  const X = (v) => L + (v - t0) / (t1 - t0) * (w - L - R);
  const Y = (v) => T + (yhi - v) / (yhi - ylo) * (h - T - B);
  g.font = "12px system-ui, sans-serif"; g.fillStyle = "#222"; g.strokeStyle = "#ccc"; g.lineWidth = 1;
  g.fillText(opt.title, L, 15);
  g.textAlign = "right";
  ticks(ylo, yhi, 5).forEach((v) => {
    g.beginPath(); g.moveTo(L, Y(v)); g.lineTo(w - R, Y(v)); g.stroke();
    g.fillText(logy ? "1e" + label(v) : label(v), L - 6, Y(v) + 4);
  });
  g.textAlign = "center";
  ticks(t0, t1, 8).forEach((v) => g.fillText(label(v), X(v), h - B + 16));
  g.fillText("t (s)", (L + w - R) / 2, h - 4);
  g.save(); g.translate(14, (T + h - B) / 2); g.rotate(-Math.PI / 2); g.fillText(opt.ylabel, 0, 0); g.restore();
  g.strokeStyle = "#888"; g.strokeRect(L, T, w - L - R, h - T - B);
  g.save(); g.beginPath(); g.rect(L, T, w - L - R, h - T - B); g.clip();
  (opt.bands || []).forEach((b) => {
    g.fillStyle = b.color; g.beginPath();
    let open = false;
    const hiPts = [];
    for (let i = 0; i < t.length; i++) {
      const a = fy(b.lo[i]), c = fy(b.hi[i]);
      if (!finite(a) || !finite(c)) continue;
      if (!open) { g.moveTo(X(t[i]), Y(a)); open = true; } else g.lineTo(X(t[i]), Y(a));
      hiPts.push([X(t[i]), Y(c)]);
    }
    for (let i = hiPts.length - 1; i >= 0; i--) g.lineTo(hiPts[i][0], hiPts[i][1]);
    g.closePath(); g.fill();
  });
  let drawn = 0;
  opt.series.forEach((s) => {
    g.strokeStyle = s.color; g.lineWidth = 1.5; g.setLineDash(s.dash ? [6, 4] : []);
    g.beginPath();
    let open = false;
    for (let i = 0; i < t.length; i++) {
      const v = fy(s.y[i]);
      if (!finite(v)) { open = false; continue; }
      if (!open) { g.moveTo(X(t[i]), Y(v)); open = true; } else g.lineTo(X(t[i]), Y(v));
      drawn++;
    }
    g.stroke();
  });
  g.setLineDash([4, 3]); g.strokeStyle = "#555";
  (opt.lines || []).forEach((l) => { g.beginPath(); g.moveTo(L, Y(fy(l.y))); g.lineTo(w - R, Y(fy(l.y))); g.stroke(); });
  g.strokeStyle = "#c33"; g.setLineDash([2, 3]);
  D.events.forEach((e) => { g.beginPath(); g.moveTo(X(e.at), T); g.lineTo(X(e.at), h - B); g.stroke(); });
  g.restore(); g.setLineDash([]);
  g.textAlign = "left"; g.fillStyle = "#c33";
  D.events.forEach((e) => g.fillText(e.what, X(e.at) + 3, T + 12));
  let lx = w - R - 8;
  g.textAlign = "right";
  opt.series.slice().reverse().forEach((s) => {
    g.fillStyle = s.color; g.fillText(s.name, lx, T + 14); lx -= g.measureText(s.name).width + 14;
  });
  (opt.lines || []).forEach((l, i) => { g.fillStyle = "#555"; g.fillText(l.name, w - R - 8, Y(fy(l.y)) - 3 - 0 * i); });
  canvas.dataset.points = String(drawn);
  return drawn;
}

// The 3D path: flown and reference, turned by dragging. Returns the points drawn.
function pathPlot(canvas) {
  let az = -0.7, el = 0.45;
  const P = D.position, Rf = D.reference;
  const all = [0, 1, 2].map((k) => P[k].concat(Rf[k]).filter(finite));
  const mid = all.map((a) => (Math.min(...a) + Math.max(...a)) / 2);
  const half = Math.max(...all.map((a) => (Math.max(...a) - Math.min(...a)) / 2), 1e-3);
  function draw() {
    const [g, w, h] = setup(canvas);
    const s = 0.42 * Math.min(w, h) / half;
    const proj = (x, y, z) => {
      const dx = x - mid[0], dy = y - mid[1], dz = z - mid[2];
      const xr = Math.cos(az) * dx - Math.sin(az) * dy, yr = Math.sin(az) * dx + Math.cos(az) * dy;
      return [w / 2 + s * xr, h / 2 - s * (Math.cos(el) * dz - Math.sin(el) * yr)];
    };
    g.strokeStyle = "#ddd"; g.lineWidth = 1;
    const b = [-half, half];
    for (const i of b) for (const j of b) {
      const seg = (a, c) => { const p = proj(...a), q = proj(...c); g.beginPath(); g.moveTo(...p); g.lineTo(...q); g.stroke(); };
      seg([mid[0] + i, mid[1] + j, mid[2] - half], [mid[0] + i, mid[1] + j, mid[2] + half]);
      seg([mid[0] + i, mid[1] - half, mid[2] + j], [mid[0] + i, mid[1] + half, mid[2] + j]);
      seg([mid[0] - half, mid[1] + i, mid[2] + j], [mid[0] + half, mid[1] + i, mid[2] + j]);
    }
    g.font = "12px system-ui, sans-serif";
    [["x", [mid[0] + half * 1.1, mid[1] - half, mid[2] - half]], ["y", [mid[0] - half, mid[1] + half * 1.1, mid[2] - half]], ["z", [mid[0] - half, mid[1] - half, mid[2] + half * 1.1]]]
      .forEach(([n, p]) => { g.fillStyle = "#888"; g.fillText(n, ...proj(...p)); });
    let drawn = 0;
    const line = (Q, color, dash) => {
      g.strokeStyle = color; g.lineWidth = 1.8; g.setLineDash(dash); g.beginPath();
      let open = false;
      for (let i = 0; i < D.t.length; i++) {
        if (![Q[0][i], Q[1][i], Q[2][i]].every(finite)) { open = false; continue; }
        const p = proj(Q[0][i], Q[1][i], Q[2][i]);
        if (!open) { g.moveTo(...p); open = true; } else g.lineTo(...p);
        drawn++;
      }
      g.stroke(); g.setLineDash([]);
    };
    line(Rf, "#888", [6, 4]);
    line(P, COLORS[0], []);
    D.events.forEach((e) => {
      const i = D.t.findIndex((t) => t >= e.at);
      if (i < 0) return;
      const p = proj(P[0][i], P[1][i], P[2][i]);
      g.fillStyle = "#c33"; g.beginPath(); g.arc(p[0], p[1], 4, 0, 2 * Math.PI); g.fill();
      g.fillText(e.what, p[0] + 6, p[1] - 6);
    });
    g.fillStyle = "#222"; g.fillText("3D path (m), reference dashed: drag to turn", 8, 16);
    canvas.dataset.points = String(drawn);
  }
  let drag = null;
  canvas.addEventListener("pointerdown", (e) => { drag = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    az += (e.clientX - drag[0]) * 0.01; el = Math.max(-1.5, Math.min(1.5, el + (e.clientY - drag[1]) * 0.01));
    drag = [e.clientX, e.clientY]; draw();
  });
  canvas.addEventListener("pointerup", () => { drag = null; });
  draw();
}

function section(title, tall) {
  const plots = document.getElementById("plots");
  const h = document.createElement("h2"); h.textContent = title; plots.appendChild(h);
  const c = document.createElement("canvas"); if (tall) c.className = "tall"; c.setAttribute("role", "img");
  c.setAttribute("aria-label", title); plots.appendChild(c);
  return c;
}

function main() {
  document.getElementById("headline").textContent =
    D.diverged ? "The flight diverged: see the last line of the table." : "Flown to the end on the nonlinear plant.";
  const table = document.getElementById("figures");
  D.figures.forEach(([k, v]) => { const r = table.insertRow(); r.insertCell().textContent = k; r.insertCell().textContent = v; });
  const ev = document.getElementById("events");
  D.events.forEach((e) => { const li = document.createElement("li"); li.textContent = `${e.at} s: ${e.what}`; ev.appendChild(li); });
  const draws = [];
  const c3 = section("Path", true);
  draws.push(() => pathPlot(c3));
  const plots = [
    ["Position error", { title: "position error |e| (m)", ylabel: "m", series: [{ name: "|e|", y: D.error, color: COLORS[0] }] }],
    ["Position error, log scale", { title: "position error |e| (m), log scale", ylabel: "m", logy: true, series: [{ name: "|e|", y: D.error, color: COLORS[0] }] }],
    ["Position", { title: "position (m), reference dashed", ylabel: "m", series: [0, 1, 2].flatMap((k) => [
      { name: "xyz"[k], y: D.position[k], color: COLORS[k] },
      { name: "xyz"[k] + " ref", y: D.reference[k], color: COLORS[k], dash: true }]) }],
    ["Attitude", { title: "attitude (rad)", ylabel: "rad", series: [
      { name: "phi", y: D.attitude[0], color: COLORS[0] }, { name: "theta", y: D.attitude[1], color: COLORS[1] },
      { name: "psi", y: D.attitude[2], color: COLORS[2] }, { name: "psi ref", y: D.psi_ref, color: COLORS[2], dash: true }] }],
    ["Thrusts", { title: "rotor thrusts (N), limits dashed", ylabel: "N",
      series: D.thrusts.map((y, i) => ({ name: "T" + (i + 1), y, color: COLORS[i] })),
      lines: [{ y: D.limits[0], name: "T_min" }, { y: D.limits[1], name: "T_max" }] }],
  ];
  if (D.estimate) {
    const E = D.estimate;
    plots.push(["Estimate", { title: "estimated position error against the truth (m), ±3σ shaded", ylabel: "m",
      series: [0, 1, 2].map((k) => ({ name: "xyz"[k], y: E.position[k].map((v, i) => finite(v) && finite(D.position[k][i]) ? v - D.position[k][i] : null), color: COLORS[k] })),
      bands: [0, 1, 2].map((k) => ({ lo: E.sigma[k].map((s) => finite(s) ? -3 * s : null), hi: E.sigma[k].map((s) => finite(s) ? 3 * s : null), color: ["rgba(31,119,180,0.12)", "rgba(255,127,14,0.12)", "rgba(44,160,44,0.12)"][k] })) }]);
  }
  plots.forEach(([title, opt]) => { const c = section(title); draws.push(() => timePlot(c, opt)); });
  draws.forEach((d) => d());
  window.addEventListener("resize", () => draws.forEach((d) => d()));
  document.body.dataset.plots = String(draws.length);
  document.body.dataset.ready = "1";
}

main();
"##;
