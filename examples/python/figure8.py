"""Fly the figure-8 from Python and plot it (matplotlib) to figure8.png.

    python examples/python/figure8.py [problems/figure8.toml] [--out figure8.png]
"""
import argparse

import hexa_mpc


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("problem", nargs="?", default="problems/figure8.toml")
    ap.add_argument("--out", default="figure8.png")
    a = ap.parse_args()
    r = hexa_mpc.track(a.problem)
    s = r.summary
    print(f"{s['problem']}: RMS {s['rms_position_error_m']:.4f} m, last lap {s['rms_position_error_last_lap_m']:.4f} m, "
          f"QP p50 {s['solve_us']['p50']:.0f} µs, {s['qp_failures']} QP failures")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    log = r.log
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    ax1.plot(log["x_ref"], log["y_ref"], "k--", lw=1, label="reference")
    ax1.plot(log["x"], log["y"], lw=1.2, label="flown")
    ax1.set(xlabel="x (m)", ylabel="y (m)", aspect="equal", title=s["problem"])
    ax1.legend()
    err = ((log["x"] - log["x_ref"]) ** 2 + (log["y"] - log["y_ref"]) ** 2 + (log["z"] - log["z_ref"]) ** 2) ** 0.5
    ax2.semilogy(log["t"], err)
    ax2.set(xlabel="t (s)", ylabel="position error (m)")
    fig.tight_layout()
    fig.savefig(a.out, dpi=120)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
