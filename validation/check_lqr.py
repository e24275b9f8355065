"""Cross-checks `hexa-mpc lqr` against python-control: K and P of the discrete LQR of the
zero-order-hold discretisation (for several Q, R, dt) and of the continuous LQR, about
hover at the origin with zero yaw, for the paper's hexacopter and for a quadrotor, a
canted octocopter and an X8 (four and eight rotors). The linearisation and its ZOH are rebuilt here from
the CasADi model and SciPy's expm, independently of the Rust code.

Tolerance: 1e-6 relative, entry-wise, with an absolute floor of 1e-9 times the largest
entry of the matrix compared.
"""
import sys
import tempfile

import control
import numpy as np
from scipy.linalg import expm

from common import Checker, call_json, vec
from hexamodel import build, preset_rotors


def hover_ab(rotors=None):
    """A and B at hover: equal thrusts m g / (sum of the rotors' lift per thrust), which
    hold every preset still (checked: f = 0)."""
    model, p = build(None if rotors is None else {"rotors": rotors})
    x = np.zeros(12)
    n = 6 if rotors is None else len(rotors)
    lift = n if rotors is None else sum(eta * axis[2] for _, axis, _, eta in rotors)
    T = np.full(n, p["m"] * p["g"] / lift)
    f, A, B = (np.array(v) for v in model(x, T, np.zeros(3), np.zeros(3), np.zeros(3)))
    assert abs(f).max() < 1e-12
    return A, B


def zoh(A, B, dt):
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A * dt
    M[:n, n:] = B * dt
    E = expm(M)
    return E[:n, :n], E[:n, n:]


CASES = [
    # (Q diagonal, R diagonal, dt)
    ([50] * 3 + [5] * 3 + [5] * 3 + [0.5] * 3, [0.01] * 6, 0.02),
    ([50] * 3 + [5] * 3 + [5] * 3 + [0.5] * 3, [0.01] * 6, None),
    ([10, 20, 30, 1, 2, 3, 4, 5, 6, 0.1, 0.2, 0.3], [0.1, 0.2, 0.3, 0.1, 0.2, 0.3], 0.01),
    ([1] * 12, [1] * 6, 0.05),
    ([1] * 12, [1] * 6, None),
    ([100] * 3 + [1] * 9, [0.001] * 6, 0.1),
]


AIRFRAMES = [
    # (vehicle keys, rotor table, Q diagonal, R per rotor, dt)
    ('airframe = "quad_x"', preset_rotors("quad_x"), [50] * 3 + [5] * 3 + [5] * 3 + [0.5] * 3, 0.01, 0.02),
    ('airframe = "quad_x"', preset_rotors("quad_x"), [1] * 12, 1.0, None),
    ('airframe = "octo_x"\ncant = 0.2', preset_rotors("octo_x", cant=0.2), [10] * 12, 0.1, 0.01),
    ('airframe = "coax_x8"\ncoax_efficiency = 0.8', preset_rotors("coax_x8", lower=0.8), [50] * 3 + [5] * 9, 0.01, 0.05),
]


def main():
    check = Checker("LQR cross-check (python-control)", 1e-6, 0.0, "absolute floor 1e-9 x largest entry")
    cases = [(None, None, q, r, dt) for q, r, dt in CASES]
    for keys, rotors, q, r, dt in AIRFRAMES:
        with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as fh:
            fh.write(f"[vehicle]\n{keys}\n")
        cases.append((fh.name, rotors, q, [r] * len(rotors), dt))
    for k, (vehicle_file, rotors, q, r, dt) in enumerate(cases):
        A, B = hover_ab(rotors)
        args = ["lqr", f"--q={vec(q)}", f"--r={vec(r)}", "--json"]
        if vehicle_file:
            args += ["--vehicle", vehicle_file]
        Q, R = np.diag(q), np.diag(r)
        if dt is None:
            K, P, _ = control.lqr(A, B, Q, R)
            label = f"case {k} ({len(r)} rotors) continuous"
        else:
            Ad, Bd = zoh(A, B, dt)
            K, P, _ = control.dlqr(Ad, Bd, Q, R)
            args.append(f"--dt={dt}")
            label = f"case {k} ({len(r)} rotors) dt={dt}"
        ours = call_json(args)
        for name, mine, ref in (("K", ours["K"], K), ("P", ours["P"], P)):
            ref = np.asarray(ref)
            check.abs = 1e-9 * abs(ref).max()
            check.compare(f"{label} {name}", mine, ref)
    return check.finish()


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
