"""A small grid over the MPC's position and attitude weights on the figure-8, results as a
table (RMS error, last lap, median solve time).

    python examples/python/tune_weights.py [problems/figure8.toml] [--duration 12]
"""
import argparse
import itertools

import hexa_mpc


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("problem", nargs="?", default="problems/figure8.toml")
    ap.add_argument("--duration", type=float, default=12.0)
    a = ap.parse_args()
    base = hexa_mpc.Problem.load(a.problem).with_duration(a.duration)
    print(f"{'position':>9} {'attitude':>9} {'rms (m)':>9} {'max (m)':>9} {'QP p50 (µs)':>12}")
    for wp, wa in itertools.product([10.0, 50.0, 200.0], [1.0, 5.0, 20.0]):
        q = [wp] * 3 + [5.0] * 3 + [wa] * 3 + [0.5] * 3
        r = [0.1] * 6
        s = hexa_mpc.track(base.with_weights(q, r)).summary
        print(f"{wp:9.0f} {wa:9.0f} {s['rms_position_error_m']:9.4f} {s['max_position_error_m']:9.4f} {s['solve_us']['p50']:12.0f}")


if __name__ == "__main__":
    main()
