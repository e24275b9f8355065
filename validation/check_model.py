"""Cross-checks `hexa-mpc linearize` (f, analytic A, B; the estimator's disturbance
columns E and the accelerometer's specific force with its velocity Jacobian) against
CasADi's automatic differentiation of docs/model.md, at hover and at 50 seeded random points
with wind, force and moment, then at 12 points with the optional quadratic drag on, then at
12 points for each preset airframe (with and without cant, the Y6 and X8 with weaker lower
rotors; four, six and eight rotors) and for random rotor tables of 6, 8 and 12 rows with
tilted axes, off-plane hubs and per-rotor coefficients.

Tolerance: 1e-9 relative per entry, 1e-12 absolute near zero.
"""
import math
import sys
import tempfile

import numpy as np

from common import Checker, call_json, vec
from hexamodel import TABLE1, build, build_estimation, preset_rotors


def random_point(rng, rotors=6):
    x = np.zeros(12)
    x[0:3] = rng.uniform(-10, 10, 3)
    x[3:6] = rng.uniform(-5, 5, 3)
    x[6:9] = rng.uniform(-1.2, 1.2, 3)
    x[9:12] = rng.uniform(-3, 3, 3)
    T = rng.uniform(0.0, TABLE1["t_max"], rotors)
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

    # Airframes: the presets from docs/model.md's description, and a random rotor table.
    presets = [
        ('airframe = "hexa_x"', preset_rotors("hexa_x")),
        ("cant = 0.3", preset_rotors("hexa", cant=0.3)),
        ('airframe = "hexa_x"\ncant = -0.2', preset_rotors("hexa_x", cant=-0.2)),
        ('airframe = "coax_y6"\ncoax_efficiency = 0.8', preset_rotors("coax_y6", lower=0.8)),
        ('airframe = "coax_y6"\ncoax_efficiency = 0.7\ncant = 0.15', preset_rotors("coax_y6", cant=0.15, lower=0.7)),
        ('airframe = "quad_x"', preset_rotors("quad_x")),
        ('airframe = "quad_plus"\ncant = 0.1', preset_rotors("quad_plus", cant=0.1)),
        ('airframe = "octo_x"\ncant = -0.25', preset_rotors("octo_x", cant=-0.25)),
        ('airframe = "coax_x8"\ncoax_efficiency = 0.8', preset_rotors("coax_x8", lower=0.8)),
    ]
    for n in (6, 8, 12):
        presets.append(random_table(rng, n))
    for keys, rotors in presets:
        with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as fh:
            fh.write(f"[vehicle]\ndrag_area = [{drag[0]}, {drag[1]}, {drag[2]}]\n{keys}\n")
            vehicle_file = fh.name
        model_a, _ = build({"drag_area": drag, "rotors": rotors})
        est_a, _ = build_estimation({"drag_area": drag, "rotors": rotors})
        points = [random_point(rng, len(rotors)) for _ in range(12)]
        run(check, model_a, points, vehicle_file, est_a)
    return check.finish()


def random_table(rng, n):
    """A random rotor table of n rows: tilted axes, off-plane hubs, per-rotor coefficients
    and efficiencies (the problem file's keys, and the (position, axis, torque per thrust,
    efficiency) rows the CasADi model takes)."""
    lines, table = [], []
    for i in range(n):
        a = i * 2 * math.pi / n + rng.uniform(-0.3, 0.3)
        r = (0.36 * math.cos(a), 0.36 * math.sin(a), rng.uniform(-0.05, 0.05))
        axis = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), 1.0])
        s, kq, kt, eta = (1 if i % 2 == 0 else -1), rng.uniform(2e-7, 5e-7), rng.uniform(2e-5, 4e-5), rng.uniform(0.6, 1.0)
        lines.append(f"[[vehicle.rotors]]\nposition = [{vec(r)}]\naxis = [{vec(axis)}]\n"
                     f"spin = \"{'cw' if s > 0 else 'ccw'}\"\nk_thrust = {kt!r}\nk_torque = {kq!r}\nefficiency = {eta!r}\n")
        table.append((r, tuple(axis / np.linalg.norm(axis)), s * kq / kt, eta))
    return "\n".join(lines), table


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
