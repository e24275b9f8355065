"""A nonlinear MPC reference (CasADi Opti + IPOPT) next to hexa-mpc's LTV-MPC.

Both fly the same closed loop: the problem file's trajectory, horizon, rate, weights,
thrust limits and mean wind, from rest at the reference's start, on the full nonlinear
model (docs/model.md, rebuilt in CasADi by validation/hexamodel.py) integrated by RK4 at the
file's plant step. Turbulence is switched off for both, since the Dryden generator of
hexa-sim is not rebuilt here: the comparison is of the controllers alone.

- hexa-mpc: `hexa-mpc track VARIANT` on the file with `turbulence = 0` (and, for the
  second case, `t_max` lowered so the thrust bounds are active while catching up).
- NMPC: the same optimal-control problem with the nonlinear dynamics instead of their
  linearisation: min ½ Σ (δxᵀ Q δx + δuᵀ R δu) + ½ δx_Nᵀ P_N δx_N, x_{k+1} = RK4(f, x_k,
  T_k, h) (two substeps), T_min ≤ T ≤ T_max, x_0 = measured state; references from
  `hexa-mpc reference` (the flatness map); P_N from the DARE of the zero-order hold at the
  last reference point (SciPy). Multiple shooting, warm-started from the shifted previous
  solution, IPOPT to 1e-8.

Prints RMS position error over the run and over the last lap, and the median solve time.
"""
import json
import re
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import casadi as ca
import numpy as np
import scipy.linalg as sla

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "validation"))
import common  # noqa: E402
import hexamodel  # noqa: E402


def variant(text, t_max):
    """The problem text with turbulence off and optionally a lower rotor limit."""
    # The [disturbance] key (a number), not the [sweep] range (a list).
    text, n = re.subn(r"(?m)^turbulence\s*=\s*[-+0-9.eE]+\s*(#.*)?$", "turbulence = 0.0", text)
    if n != 1:
        sys.exit("nmpc: expected one `turbulence = <number>` line in the problem file")
    if t_max is not None:
        if re.search(r"(?m)^\[vehicle\]", text):
            sys.exit("nmpc: the problem has its own [vehicle] table; edit t_max by hand")
        text = re.sub(r"(?m)^\[sweep\][\s\S]*$", "", text)
        text += f"\n[vehicle]\nt_max = {t_max}\n"
    return text


def hexa(args):
    out = subprocess.run([common.release_cli(), *args], capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"nmpc: hexa-mpc {' '.join(args)}: {out.stderr.strip()}")
    return out.stdout


def rms(err):
    return float(np.sqrt(np.mean(np.square(err))))


def nmpc_run(cfg, ref, vehicle):
    ctl = cfg["controller"]
    rate, n = ctl["rate"], ctl["horizon"]
    h = 1.0 / rate
    w = ctl["weights"]
    q = np.array([w["position"]] * 3 + [w["velocity"]] * 3 + [w["attitude"]] * 3 + [w["rates"]] * 3, float)
    r = np.array([w["thrust"]] * 6, float)
    Q, R = np.diag(q), np.diag(r)
    model, p = hexamodel.build(vehicle)
    wind = np.array(cfg["disturbance"].get("wind", [0.0, 0.0, 0.0]), float)
    zero3 = np.zeros(3)

    def f(x, t):
        return model(x, t, wind, zero3, zero3)[0]

    def rk4(x, t, dt):
        k1 = f(x, t)
        k2 = f(x + dt / 2 * k1, t)
        k3 = f(x + dt / 2 * k2, t)
        k4 = f(x + dt * k3, t)
        return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    xs, ts = ca.MX.sym("x", 12), ca.MX.sym("t", 6)
    step = xs
    for _ in range(2):
        step = rk4(step, ts, h / 2)
    F = ca.Function("F", [xs, ts], [step])

    # Terminal cost: DARE of the zero-order hold about the last reference point.
    xr_end, tr_end = ref[-1, 1:13], ref[-1, 13:19]
    _, A, B = model(xr_end, tr_end, wind, zero3, zero3)
    M = np.zeros((18, 18))
    M[:12, :12], M[:12, 12:] = np.array(A), np.array(B)
    E = sla.expm(M * h)
    P_N = sla.solve_discrete_are(E[:12, :12], E[:12, 12:], Q, R)

    opti = ca.Opti()
    X, U = opti.variable(12, n + 1), opti.variable(6, n)
    x0, XR, UR = opti.parameter(12), opti.parameter(12, n + 1), opti.parameter(6, n)
    J = 0
    for k in range(n):
        dx, du = X[:, k] - XR[:, k], U[:, k] - UR[:, k]
        J += 0.5 * (ca.dot(dx, Q @ dx) + ca.dot(du, R @ du))
        opti.subject_to(X[:, k + 1] == F(X[:, k], U[:, k]))
    dx = X[:, n] - XR[:, n]
    J += 0.5 * ca.dot(dx, P_N @ dx)
    opti.minimize(J)
    opti.subject_to(X[:, 0] == x0)
    opti.subject_to(opti.bounded(p["t_min"], ca.vec(U), p["t_max"]))
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "tol": 1e-8, "sb": "yes"})
    solve = opti.to_function("nmpc", [x0, XR, UR, X, U], [X, U])

    steps = int(round(cfg["sim"]["duration"] * rate))
    dt = cfg["sim"]["dt"]
    per = int(round(h / dt))
    x = np.zeros(12)
    x[0:3] = ref[0, 1:4]
    x[8] = ref[0, 9]
    xg = np.tile(x[:, None], (1, n + 1))
    ug = np.tile(ref[0, 13:19][:, None], (1, n))
    errors, times = [], []
    for k in range(steps):
        xr, ur = ref[k : k + n + 1, 1:13].T, ref[k : k + n, 13:19].T
        errors.append(np.linalg.norm(x[0:3] - ref[k, 1:4]))
        start = time.perf_counter()
        Xs, Us = solve(x, xr, ur, xg, ug)
        times.append(time.perf_counter() - start)
        Xs, Us = np.array(Xs), np.array(Us)
        u = np.clip(Us[:, 0], p["t_min"], p["t_max"])
        for _ in range(per):
            x = np.array(rk4(x, u, dt)).ravel()
        if not np.all(np.isfinite(x)) or x[2] < 0.0:
            sys.exit(f"nmpc: the closed loop diverged at t = {k * h:.2f} s")
        # Shifted warm start.
        xg = np.hstack([Xs[:, 1:], Xs[:, -1:]])
        xg[:, 0] = x
        ug = np.hstack([Us[:, 1:], Us[:, -1:]])
    return np.array(errors), np.array(times)


def case(problem, t_max):
    text = variant(Path(problem).read_text(), t_max)
    cfg = tomllib.loads(text)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / (Path(problem).stem + ".toml")
        path.write_text(text)
        out = Path(tmp) / "out"
        hexa(["track", str(path), "--out", str(out), "--quiet", "--solver", "riccati"])
        summary = json.loads((out / "summary.json").read_text())
        ref_csv = hexa(["reference", str(path)])
    ref = np.loadtxt(ref_csv.splitlines()[1:], delimiter=",")
    vehicle = cfg.get("vehicle", {})
    errors, times = nmpc_run(cfg, ref, vehicle)
    rate = cfg["controller"]["rate"]
    lap = cfg["trajectory"].get("period")
    tail = errors[-int(round(lap * rate)) :] if lap else errors
    return {
        "ltv_rms": summary["rms_position_error_m"],
        "ltv_last_lap": summary.get("rms_position_error_last_lap_m"),
        "ltv_step_us": summary["step_us"]["p50"],
        "nmpc_rms": rms(errors),
        "nmpc_last_lap": rms(tail),
        "nmpc_solve_ms": float(np.median(times) * 1e3),
        "failures": summary["qp_failures"],
    }


def main(problem):
    print(f"Nonlinear MPC (CasADi {ca.__version__} Opti + IPOPT) against hexa-mpc's LTV-MPC "
          f"(riccati backend), {Path(problem).name}, turbulence off")
    print(f"{'case':<22} {'LTV RMS m':>10} {'NMPC RMS m':>11} {'LTV/NMPC':>9} "
          f"{'LTV lap m':>10} {'NMPC lap m':>11} {'LTV step us':>12} {'NMPC solve ms':>14}")
    for label, t_max in [("as in the file", None), ("t_max = 7 N", 7.0)]:
        c = case(problem, t_max)
        print(f"{label:<22} {c['ltv_rms']:>10.4f} {c['nmpc_rms']:>11.4f} "
              f"{c['ltv_rms'] / c['nmpc_rms']:>9.3f} {c['ltv_last_lap']:>10.2e} "
              f"{c['nmpc_last_lap']:>11.2e} {c['ltv_step_us']:>12.0f} {c['nmpc_solve_ms']:>14.1f}",
              flush=True)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else str(ROOT / "problems" / "figure8.toml"))
