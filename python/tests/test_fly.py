"""A controller written in Python flown inside the Rust loop (`fly`): the same flight as
the same controller in Rust, with the file's sensors and estimator in between; its
exceptions and bad answers reach the caller."""

import numpy as np
import pytest

import hexa_mpc as h

#: The flight: the time, the true state and the commands, per step.
FLIGHT = ("t",) + h.STATE_NAMES + h.THRUST_NAMES


class Wrapped:
    """The problem's own controller, called from Python."""

    def __init__(self, problem):
        self.c = h.Controller(problem)
        self.failed = []

    def prepare(self, t):
        self.c.prepare(t)

    def step(self, t, x):
        return self.c.feedback(x).thrusts

    def rotor_failed(self, rotor):
        self.failed.append(rotor)
        self.c.rotor_failed(rotor)

    def set_disturbance(self, wind, force, moment):
        self.c.set_disturbance(wind, force, moment)


@pytest.mark.parametrize(
    "file, kind",
    [("figure8_mocap.toml", "lqr"), ("rotor_failure.toml", "mpc"), ("hover_force_offset_free.toml", "mpc")],
)
def test_a_python_controller_flies_as_the_same_controller_in_rust(root, file, kind):
    """The flight (the true state and the commands at every step) bit for bit: through an
    EKF on motion capture, through a rotor failure (told to the controller), through the
    observer's disturbance (told with set_disturbance). The logged reference is the
    problem's, sampled by the loop rather than inside the MPC: within 1e-12 m (measured:
    the last bit, 4.4e-16 m)."""
    p = h.Problem.load(root / "problems" / file).with_controller(kind).with_solver("riccati").with_duration(10.0)
    want = h.track(p)
    ctl = Wrapped(p)
    got = h.fly(p, ctl)
    assert got.columns == want.columns
    for c in FLIGHT:
        assert np.array_equal(got.log[c], want.log[c]), c
    for c in ("x_ref", "y_ref", "z_ref"):
        assert np.allclose(got.log[c], want.log[c], rtol=0, atol=1e-12), c
    assert got.summary["diverged"] == want.summary["diverged"] is False
    assert got.summary["steps"] == want.summary["steps"]
    assert got.summary["rms_position_error_m"] == pytest.approx(want.summary["rms_position_error_m"], rel=1e-12)
    assert got.summary["controller"] == "python"
    assert ctl.failed == ([3] if file == "rotor_failure.toml" else [])


def test_its_exceptions_and_bad_answers_reach_the_caller(root):
    p = h.Problem.load(root / "problems" / "figure8.toml").with_duration(2.0)

    class Raises:
        def step(self, t, x):
            if t > 0.5:
                raise RuntimeError(f"boom at {t:g}")
            return [6.5] * 6

    with pytest.raises(RuntimeError, match="boom at 0.52"):
        h.fly(p, Raises())

    class Short:
        def step(self, t, x):
            return [6.5] * 5

    with pytest.raises(ValueError, match="thrusts"):
        h.fly(p, Short())
    with pytest.raises(ValueError, match="step"):
        h.fly(p, object())


def test_a_command_past_the_limits_is_clipped_and_counted(root):
    p = h.Problem.load(root / "problems" / "figure8.toml").with_duration(1.0)

    class Greedy:
        def step(self, t, x):
            return np.full(6, 50.0)

    r = h.fly(p, Greedy())
    # Clipped to t_max = 13 N, as the plant and the log see it.
    assert np.all(r.log["T1"] == 13.0)
    assert r.summary["saturated_fraction"] == 1.0
    assert set(r.log["clipped"]) != {""}
