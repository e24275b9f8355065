"""Problems and `track` against the CLI: the same summary to the last digit except the
measured times, the same log, the same one-line errors; the GIL released while flying."""
import json
import tomllib
import subprocess
import threading
import time

import numpy as np
import pytest

import hexa_mpc as h

# Keys that hold measured times (they differ between any two runs).
TIMED = {"solve_us", "step_us", "prepare_us", "feedback_us", "phases_p50_us", "feedback_us_missed", "wall_s"}


def untimed(summary):
    return {k: v for k, v in summary.items() if k not in TIMED}


def test_track_gives_the_cli_summary_and_log(cli, root, tmp_path):
    problem = root / "problems" / "figure8.toml"
    subprocess.run([cli, "track", str(problem), "--out", str(tmp_path), "--quiet"], check=True)
    cli_summary = json.loads((tmp_path / "summary.json").read_text())
    result = h.track(problem)
    assert untimed(result.summary) == untimed(cli_summary)
    assert set(result.summary) == set(cli_summary)
    log = np.genfromtxt(tmp_path / "log.csv", delimiter=",", names=True)
    assert result.columns == list(log.dtype.names)
    for c in result.columns:
        if c not in ("solve_us", "step_us"):
            # log.csv prints shortest round-trip decimals: the same doubles.
            assert np.array_equal(result.log[c], log[c]), c


def test_problems_from_text_and_dicts_fly_as_files(root):
    text = (root / "problems" / "hover_wind.toml").read_text()
    a = h.track(h.Problem.from_toml(text, name="hover_wind").with_duration(2.0))
    import tomllib

    b = h.track(h.Problem.from_dict(tomllib.loads(text), name="hover_wind").with_duration(2.0))
    assert untimed(a.summary) == untimed(b.summary)
    assert a.summary["steps"] == 100


def test_problem_errors_name_file_key_and_line(cli, root, tmp_path):
    bad = tmp_path / "bad.toml"
    text = (root / "problems" / "figure8.toml").read_text().replace("horizon = 20", "horizon = -3")
    bad.write_text(text)
    line = text.splitlines().index("horizon = -3") + 1
    cli_err = subprocess.run([cli, "track", str(bad)], capture_output=True, text=True)
    assert cli_err.returncode != 0
    with pytest.raises(ValueError) as e:
        h.Problem.load(bad)
    message = str(e.value)
    assert "bad.toml" in message and "controller.horizon" in message and f":{line}:" in message, message
    assert message in cli_err.stderr, (message, cli_err.stderr)
    with pytest.raises(ValueError, match="controller.horizon"):
        h.Problem.from_dict({**tomllib.loads(text.replace("horizon = -3", "horizon = 20")), "controller": {"horizon": 0}})
    with pytest.raises(ValueError, match="solver"):
        h.Problem.load(root / "problems" / "figure8.toml").with_solver("cplex")


def test_mpc_steps_from_python_like_the_closed_loop(root):
    mpc = h.Mpc.for_reference({"kind": "hover", "position": [0.0, 0.0, 2.0]}, horizon=10, period=0.02, solver="riccati")
    x = np.zeros(12)
    x[2] = 1.9  # 10 cm low: every rotor above the hover thrust
    step = mpc.step(0.0, x)
    hover = h.Model().hover()[1]
    assert (step.thrusts > hover).all()
    assert step.plan_states.shape == (11, 12) and step.plan_thrusts.shape == (10, 6)
    assert step.stats["qp_status"] == "Solved" and mpc.backend == "riccati"
    with pytest.raises(ValueError, match="x: expected shape"):
        mpc.step(0.02, np.zeros(3))


def test_track_releases_the_gil(root):
    problem = h.Problem.load(root / "problems" / "figure8.toml").with_duration(6.0)
    h.track(problem)  # warm up

    def serial():
        h.track(problem)
        h.track(problem)

    def threaded():
        threads = [threading.Thread(target=h.track, args=(problem,)) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()

    # Alternating rounds, the quickest of each: the machine is shared. Holding the GIL,
    # two threads would take as long as two calls in a row; released, on 2 cores about
    # half as long (measured 0.54).
    times = {serial: [], threaded: []}
    for _ in range(3):
        for f in (serial, threaded):
            start = time.perf_counter()
            f()
            times[f].append(time.perf_counter() - start)
    ratio = min(times[threaded]) / min(times[serial])
    assert ratio < 0.8, (ratio, times)


def test_track_result_to_pandas_when_installed(root):
    pd = pytest.importorskip("pandas")
    r = h.track(h.Problem.load(root / "problems" / "figure8.toml").with_duration(1.0))
    df = r.to_pandas()
    assert isinstance(df, pd.DataFrame) and list(df.columns) == r.columns


def test_an_mpc_on_sampled_positions_and_headings():
    ref = {"kind": "waypoints", "points": [[0, 0, 2], [1, 0, 2], [1, 1, 2.5]], "times": [0, 2, 4], "headings": [0, 0.8, 1.6]}
    mpc = h.Mpc.for_reference(ref, horizon=20, period=0.05, solver="riccati")
    x = np.zeros(12)
    x[2] = 2.0
    step = mpc.step(1.0, x)
    # The plan turns towards the reference's heading (0.4 rad at 1 s, rising).
    assert step.plan_states[-1, 8] > 0.3, step.plan_states[:, 8]
    with pytest.raises(ValueError, match="trajectory.headings"):
        h.Mpc.for_reference({**ref, "headings": [0, 1]})
    with pytest.raises(ValueError, match="not both"):
        h.Mpc.for_reference({**ref, "yaw": 0.2})


def test_mpc_from_a_model_and_a_reference():
    model = h.Model(m=4.4)
    mpc = h.Mpc(model, {"kind": "hover", "position": [0.0, 0.0, 2.0]}, horizon=10, period=0.02, solver="riccati")
    x = np.zeros(12)
    x[2] = 2.0
    step = mpc.step(0.0, x)
    # At rest on the reference: the hover thrust of the heavier vehicle, to the solver's tolerance.
    assert np.allclose(step.thrusts, model.hover()[1], atol=1e-6)
    with pytest.raises(ValueError, match="reference"):
        h.Mpc(model)


def _rk4(model, x, thrusts, dt, substeps=10):
    h_ = dt / substeps
    for _ in range(substeps):
        k1 = model.f(x, thrusts)
        k2 = model.f(x + 0.5 * h_ * k1, thrusts)
        k3 = model.f(x + 0.5 * h_ * k2, thrusts)
        k4 = model.f(x + h_ * k3, thrusts)
        x = x + h_ / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def test_prepare_then_feedback_is_the_step(root):
    """The real-time split from Python: `prepare(t)` before the measurement, then
    `feedback(x)`, commands and plans exactly what `step(t, x)` does on a closed loop
    (50 steps of the figure-8 with the Riccati backend, the plant an RK4 of the model),
    and the prepared work holds for the measured state once the catch-up is over."""
    problem = h.Problem.load(root / "problems" / "figure8.toml").with_solver("riccati")
    whole, split = h.Mpc(problem), h.Mpc(problem)
    model = h.Model()
    x = np.zeros(12)
    x[:3] = [0.0, 0.0, 4.9]  # 10 cm below the figure-8's start
    period = problem.control_period
    held = []
    for k in range(50):
        t = k * period
        a = whole.step(t, x)
        split.prepare(t)
        b = split.feedback(x)
        assert np.array_equal(a.thrusts, b.thrusts), k
        assert np.array_equal(a.plan_states, b.plan_states), k
        assert np.array_equal(a.plan_thrusts, b.plan_thrusts), k
        assert b.stats["qp_status"] == "Solved", (k, b.stats)
        held.append(b.stats["prepared_held"])
        x = _rk4(model, x, a.thrusts, period)
    # Measured: it fails on steps 1-3 only, the catch-up from 10 cm low (solved by the
    # interior point instead), as on 3 of 1200 steps of `hexa-mpc bench`.
    assert all(held[10:]) and sum(held) >= 45, held
    with pytest.raises(ValueError, match="call prepare"):
        split.feedback(x)
    with pytest.raises(ValueError, match="t: NaN s: must be finite"):
        split.prepare(float("nan"))
    split.prepare(50 * period)
    with pytest.raises(ValueError, match="x: expected shape"):
        split.feedback(np.zeros(3))
