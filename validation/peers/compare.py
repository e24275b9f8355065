"""hexa-mpc's MPC QPs through peer solvers, side by side.

1. `hexa-mpc bench PROBLEM --steps K --solver S --json` for each hexa-mpc backend gives
   its own per-step timings; the Clarabel run also exports every step's QP
   (`--export-qp`, format hexa-mpc-qp/1: min ½zᵀPz + qᵀz s.t. Az = b, lo ≤ Cz ≤ hi).
2. Each exported QP is solved by each peer; the table gives the largest deviation of its
   first move (δu_0 = z[0:6], N) from the one hexa-mpc flew (peers at their default
   tolerances, so first-order methods deviate more). A peer that returns nothing or a
   non-finite answer is counted as failed.
3. A table of median and p99 times, and the ratio of each to hexa-mpc's whole step with
   its riccati backend.

Timing: "solve" columns time the solver call alone on a solver already set up
(Clarabel, OSQP: their own Python APIs); "setup+solve" columns go through qpsolvers and
include its conversion and the solver's set-up, as a user of those packages would meet it.
"""
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "validation"))
import common  # noqa: E402


def bench(problem, steps, solver, export=None):
    args = [common.release_cli(), "bench", str(problem), "--steps", str(steps), "--solver", solver, "--json"]
    if export:
        args += ["--export-qp", str(export)]
    out = subprocess.run(args, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"hexa-mpc bench --solver {solver}: {out.stderr.strip()}")
    return json.loads(out.stdout)


def load(path):
    d = json.loads(path.read_text())
    n = d["n"]

    def mat(m):
        return sp.csc_matrix((m["vals"], (m["rows"], m["cols"])), shape=(m["nrows"], m["ncols"]))

    P = mat(d["P"])
    P = P + sp.triu(P, 1).T  # full symmetric
    lo = np.array([-np.inf if v is None else v for v in d["lo"]])
    hi = np.array([np.inf if v is None else v for v in d["hi"]])
    first = np.array(d["first_move"]) - np.array(d["reference_thrusts"])
    return dict(n=n, P=P.tocsc(), q=np.array(d["q"]), A=mat(d["A"]), b=np.array(d["b"]),
                C=mat(d["C"]), lo=lo, hi=hi, first=first)


def as_inequalities(qp):
    """lo ≤ Cz ≤ hi as G z ≤ h, absent sides dropped."""
    C = qp["C"].tocsr()
    up = np.isfinite(qp["hi"])
    dn = np.isfinite(qp["lo"])
    G = sp.vstack([C[up], -C[dn]]).tocsc()
    h = np.concatenate([qp["hi"][up], -qp["lo"][dn]])
    return G, h


def clarabel_solve(qp):
    import clarabel
    G, h = as_inequalities(qp)
    A = sp.vstack([qp["A"], G]).tocsc()
    b = np.concatenate([qp["b"], h])
    cones = [clarabel.ZeroConeT(qp["A"].shape[0]), clarabel.NonnegativeConeT(G.shape[0])]
    s = clarabel.DefaultSettings()
    s.verbose = False
    solver = clarabel.DefaultSolver(sp.triu(qp["P"]).tocsc(), qp["q"], A, b, cones, s)
    t = time.perf_counter()
    sol = solver.solve()
    return time.perf_counter() - t, np.array(sol.x)


def osqp_solve(qp):
    import osqp
    A = sp.vstack([qp["A"], qp["C"]]).tocsc()
    lo = np.concatenate([qp["b"], qp["lo"]])
    hi = np.concatenate([qp["b"], qp["hi"]])
    m = osqp.OSQP()
    m.setup(sp.triu(qp["P"]).tocsc(), qp["q"], A, lo, hi, verbose=False, eps_abs=1e-4, eps_rel=1e-4)
    t = time.perf_counter()
    r = m.solve()
    return time.perf_counter() - t, np.array(r.x)


def qpsolvers_solve(name):
    def run(qp):
        import qpsolvers
        G, h = as_inequalities(qp)
        t = time.perf_counter()
        x = qpsolvers.solve_qp(qp["P"], qp["q"], G, h, qp["A"], qp["b"], solver=name)
        return time.perf_counter() - t, None if x is None else np.array(x)
    return run


@contextlib.contextmanager
def quiet_stdout():
    """Silences file descriptor 1 (output written by C libraries) for the block."""
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(saved, 1)
            os.close(saved)


def casadi_solve(plugin):
    """CasADi's conic (qpsol's low-level form) with `plugin`; single-variable bound rows become variable bounds,
    the dynamics (and any coupling rows) linear constraints. Set-up is outside the timing.
    HPIPM detects the stage structure itself (z = [u_0, x_1, u_1, …, x_N] is its
    [x_0, u_0, x_1, …] with nx_0 = 0; telling it the sizes gives the same answers)."""
    def run(qp):
        import casadi as ca
        n = qp["n"]
        C = qp["C"].tocsr()
        lbx, ubx = np.full(n, -np.inf), np.full(n, np.inf)
        rows = []
        for i in range(C.shape[0]):
            cols, vals = C.indices[C.indptr[i]:C.indptr[i + 1]], C.data[C.indptr[i]:C.indptr[i + 1]]
            if len(cols) == 1:
                lo, hi = sorted((qp["lo"][i] / vals[0], qp["hi"][i] / vals[0]))
                lbx[cols[0]], ubx[cols[0]] = max(lbx[cols[0]], lo), min(ubx[cols[0]], hi)
            else:
                rows.append(i)
        G = sp.vstack([qp["A"], C[rows]]).tocsc()
        lba = np.concatenate([qp["b"], qp["lo"][rows]])
        uba = np.concatenate([qp["b"], qp["hi"][rows]])
        H = qp["P"].tocsc()
        def dm(m):
            m = m.tocsc()
            return ca.DM(ca.Sparsity(m.shape[0], m.shape[1], m.indptr.tolist(), m.indices.tolist()), m.data)
        Hd, Gd = dm(H), dm(G)
        opts = {"print_problem": False, "error_on_fail": False}
        if plugin == "qpoases":
            opts["printLevel"] = "none"
        elif plugin == "osqp":
            opts["osqp"] = {"verbose": False, "eps_abs": 1e-4, "eps_rel": 1e-4}
        elif plugin == "hpipm":
            # At 1e-8 HPIPM runs into its iteration limit on these QPs; 1e-6 converges.
            opts["hpipm"] = {"mode": "balance", "iter_max": 100, "res_g_max": 1e-6,
                             "res_b_max": 1e-6, "res_d_max": 1e-6, "res_m_max": 1e-6}
        with quiet_stdout():  # qpOASES prints its licence banner from C at set-up
            S = ca.conic("S", plugin, {"h": Hd.sparsity(), "a": Gd.sparsity()}, opts)
        with quiet_stdout():
            t = time.perf_counter()
            r = S(h=Hd, g=qp["q"], a=Gd, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
            dt = time.perf_counter() - t
        ok = S.stats().get("success", True)
        return dt, np.array(r["x"]).ravel() if ok else None
    return run


PEERS = [
    ("Clarabel (Python), solve", clarabel_solve),
    ("OSQP 1e-4 (Python), solve", osqp_solve),
    ("PIQP, setup+solve", qpsolvers_solve("piqp")),
    ("ProxSuite (proxqp), setup+solve", qpsolvers_solve("proxqp")),
    ("DAQP, setup+solve", qpsolvers_solve("daqp")),
    ("OSQP, setup+solve", qpsolvers_solve("osqp")),
    ("Clarabel, setup+solve", qpsolvers_solve("clarabel")),
    ("CasADi conic hpipm 1e-6, solve", casadi_solve("hpipm")),
    ("CasADi conic osqp 1e-4, solve", casadi_solve("osqp")),
    # Dense active set from a cold start: about a second per QP here, so every 20th QP.
    ("CasADi conic qpoases, solve (1 in 20)", casadi_solve("qpoases"), 20),
]


def pct(v, q):
    return float(np.percentile(np.array(v), q))


def main():
    problem = Path(sys.argv[1])
    steps = int(sys.argv[2]) if len(sys.argv) > 2 else 200
    ours = {}
    with tempfile.TemporaryDirectory() as d:
        bench(problem, steps, "clarabel", export=d)  # its timings include the export: unused
        qps = [load(p) for p in sorted(Path(d).glob("qp_*.json"))]
    for s in ("clarabel", "riccati"):
        ours[s] = bench(problem, steps, s)
    base = ours["riccati"]["step_us"]["p50"]
    print(f"{problem.name}: {len(qps)} QPs of {qps[0]['n']} variables (N = {ours['clarabel']['horizon']})")
    print(f"{'solver':36} {'p50 µs':>9} {'p99 µs':>9} {'p50 / hexa-mpc riccati step':>28} {'max |Δu0| N':>12} {'failed':>7}")
    for s, r in ours.items():
        for what in ("solve_us", "step_us"):
            p = r[what]
            label = f"hexa-mpc {s}, {'QP solve' if what == 'solve_us' else 'whole step'}"
            print(f"{label:36} {p['p50']:9.0f} {p['p99']:9.0f} {p['p50'] / base:28.2f} {'-':>12} {'-':>7}")
    for name, fn, *stride in PEERS:
        times, failed, dev = [], 0, 0.0
        try:
            for qp in qps[:: stride[0] if stride else 1]:
                t, x = fn(qp)
                times.append(t * 1e6)
                if x is None or not np.all(np.isfinite(x[:6])):
                    failed += 1
                else:
                    dev = max(dev, float(np.max(np.abs(x[:6] - qp["first"]))))
        except Exception as e:  # a peer that is not installed or fails: say so, go on
            print(f"{name:36} failed: {type(e).__name__}: {e}")
            continue
        print(f"{name:36} {pct(times, 50):9.0f} {pct(times, 99):9.0f} {pct(times, 50) / base:28.2f} {dev:12.1e} {failed:7d}")


if __name__ == "__main__":
    main()
