"""Problems and `track` against the CLI: the same summary to the last digit except the
measured times, the same log, the same one-line errors; the GIL released while flying."""
import csv
import json
import tomllib
import subprocess
import threading
import time

import numpy as np
import pytest

import hexa_mpc as h

# Keys that hold measured times (they differ between any two runs).
TIMED = {
    "solve_us", "step_us", "prepare_us", "feedback_us", "phases_p50_us", "feedback_us_missed",
    "solve_paths", "worst_step", "wall_s",
}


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
    with open(tmp_path / "log.csv", newline="") as f:
        words = list(csv.DictReader(f))
    for c in result.columns:
        if result.log[c].dtype.kind == "U":
            # The word columns: the same words, row by row.
            assert list(result.log[c]) == [row[c] for row in words], c
        elif c not in ("solve_us", "step_us", "prepare_us", "feedback_us"):
            # log.csv prints shortest round-trip decimals: the same doubles.
            assert np.array_equal(result.log[c], log[c]), c
    assert set(result.log["qp_status"]) == {"solved"}
    assert set(result.log["rotors"]) == {"123456"}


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
    """While `track` flies in one thread, Python code runs in another: the main thread
    counts for as long as the flight lasts. Holding the GIL, `track` would leave it no
    turn until the flight ended (a count of zero or one); released, it counts freely. No
    clock and no free core needed: on a busy machine the count is smaller, never zero."""
    problem = h.Problem.load(root / "problems" / "figure8.toml").with_duration(6.0)
    started = threading.Event()

    def fly():
        started.set()
        h.track(problem)

    t = threading.Thread(target=fly)
    t.start()
    started.wait()
    count = 0
    while t.is_alive():
        count += 1
    t.join()
    # Measured: millions on an idle machine; 1000 is a margin of three orders.
    assert count > 1000, count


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


def test_prepare_then_feedback_answers_the_qp(root):
    """The real-time split from Python, `prepare(t)` before the measurement and then
    `feedback(x)` (Riccati: the backward recursion, then a forward pass from x), commands
    the optimum of the MPC's QP for the measured state: an MPC solving the same problem
    by Clarabel's interior point, a different algorithm, from the same states, commands
    the same thrusts to 3e-3 N (measured: within 5.2e-5 on every step but the tenth,
    1.4e-3 there; each MPC linearises along its own shifted plan, so their QPs differ
    slightly, and on the same QPs the two agree to 7e-7; that one step's difference is
    not the kept linearisations, which do not change it when turned off, and its cause
    is not established). A stale or wrong prepared answer is off by tenths of a
    newton. 50 closed-loop steps of the figure-8, the plant an RK4 of the model from
    10 cm low; the prepared work holds for the measured state once the catch-up is
    over."""
    problem = h.Problem.load(root / "problems" / "figure8.toml")
    split, reference = h.Mpc(problem.with_solver("riccati")), h.Mpc(problem.with_solver("clarabel"))
    model = h.Model()
    x = np.zeros(12)
    x[:3] = [0.0, 0.0, 4.9]  # 10 cm below the figure-8's start
    period = problem.control_period
    held, worst = [], 0.0
    for k in range(50):
        t = k * period
        split.prepare(t)
        b = split.feedback(x)
        a = reference.step(t, x)
        worst = max(worst, float(np.max(np.abs(a.thrusts - b.thrusts))))
        assert b.stats["qp_status"] == "Solved", (k, b.stats)
        held.append(b.stats["prepared_held"])
        # A held guess is the path `held`; a miss is solved again another way.
        assert (b.stats["qp_path"] == "held") == b.stats["prepared_held"], b.stats
        x = _rk4(model, x, b.thrusts, period)
    assert worst < 3e-3, worst
    # The catch-up from 10 cm low may miss on its first steps (solved again another
    # way); from the tenth step on every prepared guess holds.
    assert all(held[10:]) and sum(held) >= 45, held
    with pytest.raises(ValueError, match="call prepare"):
        split.feedback(x)
    with pytest.raises(ValueError, match="t: NaN s: must be finite"):
        split.prepare(float("nan"))
    split.prepare(50 * period)
    with pytest.raises(ValueError, match="x: expected shape"):
        split.feedback(np.zeros(3))


def test_mpc_of_a_problem_is_the_controller_track_flies(root):
    """`Mpc(problem)` is the problem's controller as `track` builds it, wrappers included:
    stepped on the states `track` logged for `figure8_delay.toml` (20 ms delay,
    compensated), it commands the thrusts `track` logged, bit for bit. Without the delay
    compensation (the bare MPC) the commands differ by newtons."""
    problem = h.Problem.load(root / "problems" / "figure8_delay.toml").with_solver("riccati").with_duration(2.0)
    for k, out, logged in _replayed(problem, h.track(problem)):
        assert np.array_equal(out.thrusts, logged), (k, out.thrusts, logged)


def _replayed(problem, result, events=None):
    """`Mpc(problem)` stepped on the states `result` logged: per step, its index, the
    step's answer and the thrusts logged. `events` maps a step to what to tell the MPC
    before it."""
    col = {c: i for i, c in enumerate(result.columns)}
    states = result.data[:, [col[n] for n in h.STATE_NAMES]]
    thrusts = result.data[:, [col[f"T{i}"] for i in range(1, 7)]]
    mpc = h.Mpc(problem)
    rate = 1.0 / problem.control_period
    out = []
    for k in range(len(states)):
        if events and k in events:
            events[k](mpc)
        # k / rate, as the loop counts time (k * period differs in the last bit).
        out.append((k, mpc.step(k / rate, states[k]), thrusts[k]))
    return out


def test_an_mpc_is_told_rotor_failures_and_disturbances(root):
    """`rotor_failed` and `set_disturbance` change what the MPC plans with: a failed
    rotor is commanded 0 N from the next step on; told a 10 N body force downwards at
    hover, the MPC asks for more thrust in all than told nothing (the force is in its
    model); a wrong argument is a ValueError naming it."""
    problem = h.Problem.load(root / "problems" / "hover_wind.toml").with_solver("riccati")
    hover = np.zeros(12)
    hover[:3] = [0.0, 0.0, 5.0]  # the file's hover point, at rest
    told, plain = h.Mpc(problem), h.Mpc(problem)
    told.set_disturbance(wind=[0.0, 0.0, 0.0], force=[0.0, 0.0, -10.0])
    plain.set_disturbance(wind=[0.0, 0.0, 0.0])
    assert told.step(0.0, hover).thrusts.sum() > plain.step(0.0, hover).thrusts.sum() + 5.0
    told.rotor_failed(2)
    assert told.step(0.02, hover).thrusts[1] == 0.0
    with pytest.raises(ValueError, match="rotor: 7: must be within 1..6"):
        told.rotor_failed(7)
    with pytest.raises(ValueError, match="force"):
        told.set_disturbance(force=[1.0, 2.0])
    with pytest.raises(ValueError, match="moment"):
        told.set_disturbance(moment=[float("nan"), 0.0, 0.0])


def test_an_mpc_for_a_reference_takes_the_delay_it_is_given():
    ref = {"kind": "circle", "center": [0, 0, 2], "radius": 1.0, "period": 6.0}
    x = np.zeros(12)
    x[:3] = [1.0, 0.0, 2.0]
    plain = h.Mpc.for_reference(ref, horizon=10, period=0.02, solver="riccati")
    delayed = h.Mpc.for_reference(ref, horizon=10, period=0.02, solver="riccati", delay=0.04)
    a, b = plain.step(0.0, x), delayed.step(0.0, x)
    # The delayed one plans for the state 40 ms on (the reference moved 4 cm meanwhile).
    assert np.max(np.abs(a.thrusts - b.thrusts)) > 1e-3, (a.thrusts, b.thrusts)


def test_every_error_a_user_can_cause_is_a_value_error(root):
    problem = h.Problem.load(root / "problems" / "figure8.toml")
    with pytest.raises(ValueError, match="horizon: -1"):
        problem.with_horizon(-1)
    with pytest.raises(ValueError, match="runs: -5"):
        h.sweep(problem, runs=-5)
    with pytest.raises(ValueError, match="trajectory.center\\[1\\]: object"):
        h.Problem.from_dict({"trajectory": {"kind": "hover", "center": [0, object(), 1]}})
    with pytest.raises(ValueError, match="trajectory.kind: set"):
        h.Problem.from_dict({"trajectory": {"kind": {1, 2}}})


def test_an_mpc_steps_from_another_thread(root):
    """A controller built in one thread and stepped in another works (no PanicException,
    which `except Exception` would not catch)."""
    mpc = h.Mpc(h.Problem.load(root / "problems" / "figure8.toml").with_solver("riccati"))
    x = np.zeros(12)
    x[2] = 5.0
    out = []
    errors = []

    def step():
        try:
            out.append(mpc.step(0.0, x))
        except BaseException as e:  # noqa: BLE001 - the test is what is raised
            errors.append(e)

    t = threading.Thread(target=step)
    t.start()
    t.join()
    assert not errors, errors
    assert out[0].thrusts.shape == (6,)


def test_the_baselines_fly_from_python(root):
    # The SE(3) tracker and the PX4-style cascade, chosen from Python, fly the figure-8.
    problem = h.Problem.load(root / "problems" / "figure8.toml").with_duration(4.0)
    # From rest on the moving figure-8, 4 s, the catch-up is most of the RMS: measured
    # 0.072 m for the SE(3) tracker and 0.53 m for the cascade (PX4's default gains; the
    # MPC 0.12 m). Bounds about 1.3x those.
    for kind, bound in [("se3", 0.1), ("cascade", 0.7)]:
        result = h.track(problem.with_controller(kind))
        s = result.summary
        assert s["controller"] == kind and not s["diverged"], s
        assert s["rms_position_error_m"] < bound, s
        assert (result.log["flown"] == "plan").all()
    with pytest.raises(ValueError, match="controller"):
        problem.with_controller("pid")


def test_a_deadline_from_python_flies_and_counts_its_best_iterates(root):
    """A problem file's `deadline` reaches Python: `track` counts the steps that stopped at
    the budget (`flown` = best-iterate), and `Mpc(problem)` stepped on the logged states
    says which (`deadline_exit`, with the iterate's KKT residual) and commands the logged
    thrusts bit for bit (the budget is a count, not the clock), told of the rotor failure
    at 8 s as `track` tells it (`rotor_failed(3)` before that step). The figure-8 under a
    100 N/s slew bound and a tilt bound, rotor 3 failing at 8 s
    (`slew100_tilt_failure.toml`), 2 ms: a budget of 6 Riccati recursions, which the
    interior point exceeds on the catch-up from rest and after the failure."""
    text = (root / "problems" / "robustness" / "slew100_tilt_failure.toml").read_text()
    text = text.replace("[controller]\n", "[controller]\ndeadline = 2e-3\n", 1)
    problem = h.Problem.from_toml(text, name="deadline").with_duration(10.0)
    r = h.track(problem)
    assert r.summary["iteration_budget"] == 6
    exits = [k for k, f in enumerate(r.log["flown"]) if f == "best-iterate"]
    assert len(exits) == r.summary["deadline_exits"] > 0
    assert any(k >= 400 for k in exits), exits
    for k, out, logged in _replayed(problem, r, events={400: lambda mpc: mpc.rotor_failed(3)}):
        assert np.array_equal(out.thrusts, logged), k
        assert out.stats["deadline_exit"] == (k in exits), (k, out.stats)
        if out.stats["deadline_exit"]:
            assert out.stats["kkt_residual"] > 0.0
