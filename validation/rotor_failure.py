"""What the hexacopter can still do after one rotor fails, from docs/model.md's wrench map
alone (independent of the Rust code): for each failed rotor, whether hover is possible
(total thrust m g, zero roll and pitch moments) within 0 <= Ti <= T_max, and the range of
yaw moment Mz it can then produce (two linear programs). Also the rank of the remaining
wrench map.

Run: validation/.venv/bin/python validation/rotor_failure.py
"""
import math
import sys

import numpy as np
from scipy.optimize import linprog

from hexamodel import TABLE1

p = TABLE1
kT = p["rho"] * p["ct"] * p["A"] * p["R"] ** 2
kQ = p["rho"] * p["cq"] * p["A"] * p["R"] ** 3
l, s3 = p["l"], math.sqrt(3.0)
E = np.array([
    [1, 1, 1, 1, 1, 1],
    [0, 0, s3 / 2 * l, -s3 / 2 * l, -s3 / 2 * l, s3 / 2 * l],
    [l, -l, l / 2, -l / 2, l / 2, -l / 2],
    [kQ / kT * s for s in (1, -1, -1, 1, -1, 1)],
])
W = p["m"] * p["g"]


def yaw_range(failed, t_max):
    bounds = [(0.0, 0.0 if i == failed else t_max) for i in range(6)]
    A_eq, b_eq = E[:3], [W, 0.0, 0.0]
    out = []
    for sign in (1.0, -1.0):
        r = linprog(sign * E[3], A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs")
        if r.status != 0:
            return None
        out.append(E[3] @ r.x)
    return out  # [min Mz, max Mz]


def main():
    print(f"hover total thrust {W:.3f} N, T_max {p['t_max']} N per rotor; yaw moment per N of thrust {kQ / kT:.5f} m")
    healthy = yaw_range(None, p["t_max"])
    print(f"all rotors: Mz in [{healthy[0]:+.4f}, {healthy[1]:+.4f}] N m at hover")
    print("failed | rank of E | hover possible | Mz range at hover (N m)")
    for i in range(6):
        Ei = np.delete(E, i, axis=1)
        rank = np.linalg.matrix_rank(Ei)
        yr = yaw_range(i, p["t_max"])
        if yr is None:
            print(f"  T{i + 1}   |     {rank}     | no             | -")
        else:
            print(f"  T{i + 1}   |     {rank}     | yes            | [{yr[0]:+.4f}, {yr[1]:+.4f}]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
