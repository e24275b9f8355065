"""A controller described in the library's types from Python (`Reference`, `MpcConfig`,
`Controller.lqr`): the same controller as the problem file's, and the reference against
closed forms and the model."""

import numpy as np
import pytest

import hexa_mpc as h

FIGURE8 = {"kind": "figure8", "center": [0.0, 0.0, 5.0], "size": [3.0, 1.5], "period": 12.0, "yaw": 0.0}
# problems/figure8.toml's [controller.weights], per state and thrust.
Q = [50.0] * 3 + [5.0] * 3 + [5.0] * 3 + [0.5] * 3
R = [0.01] * 6


def _logged(r):
    col = {c: i for i, c in enumerate(r.columns)}
    states = r.data[:, [col[n] for n in h.STATE_NAMES]]
    thrusts = r.data[:, [col[n] for n in h.THRUST_NAMES]]
    return states, thrusts


@pytest.mark.parametrize("solver", ["clarabel", "riccati"])
def test_an_mpc_from_settings_is_the_files(root, solver):
    """Built from a Reference and an MpcConfig written out by hand, stepped on the states
    `track` logged for figure8.toml, it commands the logged thrusts bit for bit."""
    p = h.Problem.load(root / "problems" / "figure8.toml").with_solver(solver).with_duration(3.0)
    states, thrusts = _logged(h.track(p))
    model = h.Model()
    reference = h.Reference(model, FIGURE8, wind=[2.0, 0.0, 0.0])
    mpc = h.Mpc(model, reference, h.MpcConfig(horizon=20, period=0.02, q=Q, r=R, solver=solver))
    assert mpc.horizon == 20 and mpc.backend == solver
    for k in range(len(states)):
        assert np.array_equal(mpc.step(k / 50, states[k]).thrusts, thrusts[k]), k


def test_an_lqr_from_settings_is_the_files(root):
    p = h.Problem.load(root / "problems" / "figure8.toml").with_controller("lqr").with_duration(3.0)
    states, thrusts = _logged(h.track(p))
    model = h.Model()
    lqr = h.Controller.lqr(model, h.Reference(model, FIGURE8, wind=[2.0, 0.0, 0.0]), 0.02, q=Q, r=R)
    assert lqr.name == "lqr"
    for k in range(len(states)):
        assert np.array_equal(lqr.step(k / 50, states[k]).thrusts, thrusts[k]), k


def test_the_reference_is_the_figure8s_formula_and_the_model_flies_it():
    model = h.Model()
    ref = h.Reference(model, FIGURE8, wind=[2.0, 0.0, 0.0])
    w = 2 * np.pi / 12
    for t in (0.0, 1.3, 7.9):
        r = ref.at(t)
        pos = r["position"]
        # x = a sin ωt, y = b sin 2ωt and their derivatives, written out.
        for k in range(5):
            dx = 3.0 * w**k * np.sin(w * t + k * np.pi / 2)
            dy = 1.5 * (2 * w) ** k * np.sin(2 * w * t + k * np.pi / 2)
            assert np.allclose(pos[k], [dx, dy, 5.0 if k == 0 else 0.0], atol=1e-10), (t, k)
        # The reference is a trajectory of the model: f(x, T) along it is its rate.
        f = model.f(r["state"], r["thrusts"], wind=[2.0, 0.0, 0.0])
        assert np.allclose(f, r["xdot"], atol=1e-9)
    hover = h.Reference(model, {"kind": "hover", "position": [1.0, 2.0, 3.0], "yaw": 0.4}).at(5.0)
    assert np.allclose(hover["thrusts"], 4.0 * 9.806 / 6, rtol=1e-14)
    assert np.allclose(hover["state"], [1, 2, 3, 0, 0, 0, 0, 0, 0.4, 0, 0, 0], atol=1e-14)


def test_waypoints_pass_each_point_with_the_velocity_and_acceleration_given():
    model = h.Model()
    times = [0.0, 2.0, 4.0, 7.0]
    points = [[0, 0, 3], [2, 1, 3.5], [3, -1, 4], [3, 0, 3]]
    vel = [[0, 0, 0], [0.9, -0.2, 0.3], [0.1, -0.4, 0.0], [0, 0, 0]]
    acc = [[0, 0, 0], [0.2, -0.3, 0.1], [-0.5, 0.2, 0.0], [0, 0, 0]]
    ref = h.Reference.waypoints(model, times, points, velocities=vel, accelerations=acc)
    for i in (1, 2):
        pos = ref.at(times[i])["position"]
        assert np.allclose(pos[0], points[i], atol=1e-12)
        assert np.allclose(pos[1], vel[i], atol=1e-12)
        assert np.allclose(pos[2], acc[i], atol=1e-12)
    # An MPC flies it from settings.
    mpc = h.Mpc(model, ref, h.MpcConfig(solver="riccati"))
    x0 = ref.at(0.0)["state"]
    assert np.all(np.isfinite(mpc.step(0.0, x0).thrusts))


def test_settings_out_of_range_are_refused_by_name():
    model = h.Model()
    with pytest.raises(ValueError, match="solver: \"nope\""):
        h.MpcConfig(solver="nope")
    with pytest.raises(ValueError, match="horizon"):
        h.MpcConfig(horizon=0)
    with pytest.raises(ValueError, match="q"):
        h.MpcConfig(q=[1.0] * 11)
    with pytest.raises(ValueError, match="iteration_time: needs a deadline"):
        h.MpcConfig(iteration_time=1e-4)
    with pytest.raises(ValueError, match="deadline"):
        h.MpcConfig(solver="clarabel", horizon=80, deadline=1e-4)
    with pytest.raises(ValueError, match="<reference>.*trajectory.radius"):
        h.Reference(model, {"kind": "figure8", "center": [0, 0, 5], "size": [3, 1], "period": 12, "radius": 2})
    with pytest.raises(ValueError, match="velocities: 2 rows for 3 points"):
        h.Reference.waypoints(model, [0, 1, 2], [[0, 0, 1]] * 3, velocities=[[0, 0, 0]] * 2)
    with pytest.raises(ValueError, match="config must be an MpcConfig"):
        h.Mpc(model, h.Reference(model, FIGURE8))
    assert h.MpcConfig(solver="riccati", deadline=2e-3, iteration_time=2.5e-4).iteration_budget == 8
