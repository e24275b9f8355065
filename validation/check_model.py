"""Cross-checks `hexa-mpc linearize` (f, analytic A, B; the estimator's disturbance
columns E and the accelerometer's specific force with its velocity Jacobian) against
CasADi's automatic differentiation of docs/model.md, at hover and at 50 seeded random points
with wind, force and moment, then at 12 points with the optional quadratic drag on.

Tolerance: 1e-9 relative per entry, 1e-12 absolute near zero.
"""
import sys
import tempfile

import numpy as np

from common import Checker, call_json, vec
from hexamodel import TABLE1, build, build_estimation


def random_point(rng):
    x = np.zeros(12)
    x[0:3] = rng.uniform(-10, 10, 3)
    x[3:6] = rng.uniform(-5, 5, 3)
    x[6:9] = rng.uniform(-1.2, 1.2, 3)
    x[9:12] = rng.uniform(-3, 3, 3)
    T = rng.uniform(0.0, TABLE1["t_max"], 6)
    return x, T, rng.uniform(-6, 6, 3), rng.uniform(-2, 2, 3), rng.uniform(-0.2, 0.2, 3)


def run(check, model, points, vehicle_file=None, estimation=None):
    for k, (x, T, wind, force, moment) in enumerate(points):
        args = ["linearize", f"--state={vec(x)}", f"--thrust={vec(T)}", f"--wind={vec(wind)}",
                f"--force={vec(force)}", f"--moment={vec(moment)}", "--json"]
        if vehicle_file:
            args += ["--vehicle", vehicle_file]
        ours = call_json(args)
        f, A, B = (np.array(v) for v in model(x, T, wind, force, moment))
        check.compare(f"point {k} f", ours["f"], f.ravel())
        check.compare(f"point {k} A", ours["A"], A)
        check.compare(f"point {k} B", ours["B"], B)
        if estimation is not None:
            E, a, dA = (np.array(v) for v in estimation(x, T, wind, force, moment))
            check.compare(f"point {k} E", ours["E"], E)
            check.compare(f"point {k} specific force", ours["specific_force"], a.ravel())
            # The filter's accelerometer row is taken with no wind.
            _, _, dA0 = (np.array(v) for v in estimation(x, T, np.zeros(3), force, moment))
            check.compare(f"point {k} d(specific force)/dV", ours["specific_force_dv"], dA0)


def main():
    rng = np.random.default_rng(20261213)
    check = Checker("model cross-check (CasADi AD vs analytic Jacobians)", 1e-9, 1e-12)
    model, p = build()
    est, _ = build_estimation()
    hover_T = np.full(6, p["m"] * p["g"] / 6)
    hover = (np.array([0, 0, 5, 0, 0, 0, 0, 0, 0.3, 0, 0, 0.0]), hover_T, np.zeros(3), np.zeros(3), np.zeros(3))
    points = [hover] + [random_point(rng) for _ in range(50)]
    run(check, model, points, estimation=est)
    # Hover is an equilibrium: f = 0 there (against the closed form, not just CasADi).
    f_hover = call_json(["linearize", f"--state={vec(hover[0])}", f"--thrust={vec(hover_T)}", "--json"])["f"]
    check.compare("hover f = 0", f_hover, np.zeros(12))

    drag = (0.05, 0.07, 0.12)
    model_q, _ = build({"drag_area": drag})
    est_q, _ = build_estimation({"drag_area": drag})
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as fh:
        fh.write(f"[vehicle]\ndrag_area = [{drag[0]}, {drag[1]}, {drag[2]}]\n")
        vehicle_file = fh.name
    run(check, model_q, [random_point(rng) for _ in range(12)], vehicle_file, est_q)
    return check.finish()


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
