"""Cross-checks `hexa-mpc lqr` against python-control: K and P of the discrete LQR of the
zero-order-hold discretisation (for several Q, R, dt) and of the continuous LQR, about
hover at the origin with zero yaw. The linearisation and its ZOH are rebuilt here from
the CasADi model and SciPy's expm, independently of the Rust code.

Tolerance: 1e-6 relative, entry-wise, with an absolute floor of 1e-9 times the largest
entry of the matrix compared.
"""
import sys

import control
import numpy as np
from scipy.linalg import expm

from common import Checker, call_json, vec
from hexamodel import build


def hover_ab():
    model, p = build()
    x = np.zeros(12)
    T = np.full(6, p["m"] * p["g"] / 6)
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


def main():
    A, B = hover_ab()
    check = Checker("LQR cross-check (python-control)", 1e-6, 0.0, "absolute floor 1e-9 x largest entry")
    for k, (q, r, dt) in enumerate(CASES):
        args = ["lqr", f"--q={vec(q)}", f"--r={vec(r)}", "--json"]
        Q, R = np.diag(q), np.diag(r)
        if dt is None:
            K, P, _ = control.lqr(A, B, Q, R)
            label = f"case {k} continuous"
        else:
            Ad, Bd = zoh(A, B, dt)
            K, P, _ = control.dlqr(Ad, Bd, Q, R)
            args.append(f"--dt={dt}")
            label = f"case {k} dt={dt}"
        ours = call_json(args)
        for name, mine, ref in (("K", ours["K"], K), ("P", ours["P"], P)):
            ref = np.asarray(ref)
            check.abs = 1e-9 * abs(ref).max()
            check.compare(f"{label} {name}", mine, ref)
    return check.finish()


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
