"""The cost of calling `Mpc.step` from Python: each control step of a figure-8 flight
stepped again from Python (the logged states, in order, so the MPC sees the closed loop's
sequence), against the whole step `hexa-mpc bench` measures in Rust on the same problem,
in alternating rounds.

    python examples/python/bench_step.py [problems/figure8.toml] [--solver riccati] [--rounds 5]
"""
import argparse
import json
import os
import statistics
import sys
import subprocess
import time

import numpy as np

import hexa_mpc

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def python_steps(problem, states, times):
    mpc = hexa_mpc.Mpc(problem)
    dt = []
    for t, x in zip(times, states):
        x = np.ascontiguousarray(x)
        start = time.perf_counter()
        mpc.step(t, x)
        dt.append(time.perf_counter() - start)
    return 1e6 * statistics.median(dt)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("problem", nargs="?", default="problems/figure8.toml")
    ap.add_argument("--solver", default="riccati")
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args()
    sys.path.insert(0, os.path.join(ROOT, "validation"))
    import common

    exe = common.release_cli()
    problem = hexa_mpc.Problem.load(a.problem).with_solver(a.solver)
    r = hexa_mpc.track(problem)
    # The states at the control instants (the log has one row per control step).
    names = hexa_mpc.STATE_NAMES
    states = np.column_stack([r.log[n] for n in names])
    times = r.log["t"]
    py, rust = [], []
    for _ in range(a.rounds):
        py.append(python_steps(problem, states, times))
        out = subprocess.run([exe, "bench", a.problem, "--solver", a.solver, "--json"], capture_output=True, text=True, check=True)
        rust.append(json.loads(out.stdout)["step_us"]["p50"])
    p, q = statistics.median(py), statistics.median(rust)
    print(f"{problem.name}, {a.solver}: Mpc.step from Python p50 {p:.1f} µs; Rust whole step p50 {q:.1f} µs; "
          f"overhead {p - q:+.1f} µs (medians of {a.rounds} alternating rounds)")


if __name__ == "__main__":
    main()
