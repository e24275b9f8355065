"""The pieces of the loop a user assembles around a vehicle hexa-mpc does not simulate:
the problem's start and reference, any controller a problem describes, the disturbance
observer. Compared with what `track` logged and with the file's own numbers."""

import numpy as np
import pytest

import hexa_mpc as h


def _columns(result, names):
    col = {c: i for i, c in enumerate(result.columns)}
    return result.data[:, [col[n] for n in names]]


def test_the_start_and_the_reference_are_what_track_logs(root):
    p = h.Problem.load(root / "problems" / "figure8.toml").with_duration(2.0)
    r = h.track(p)
    x0, u0 = p.initial
    assert np.array_equal(x0, _columns(r, h.STATE_NAMES)[0])
    # docs/model.md: hover, m g / 6 per rotor, at rest at the reference's start.
    assert np.allclose(u0, 4.0 * 9.806 / 6, rtol=1e-15)
    refs = _columns(r, [f"{n}_ref" for n in ("x", "y", "z")])
    rate = 1.0 / p.control_period
    for k in (0, 17, 99):
        assert np.array_equal(p.reference(k / rate)[0][:3], refs[k])
    # The figure-8's formula: x = a sin(ωt), y = b sin(2ωt), z = 5, with ω = 2π/12.
    w = 2 * np.pi / 12
    t = 1.3
    assert np.allclose(p.reference(t)[0][:3], [3 * np.sin(w * t), 1.5 * np.sin(2 * w * t), 5.0], atol=1e-12)


def test_a_controller_of_any_kind_commands_what_track_flew(root):
    """`Controller(problem)` is the problem's own controller: the LQR and the SE(3)
    controller, stepped on the states `track` logged, command its thrusts bit for bit."""
    for kind in ("lqr", "se3"):
        p = h.Problem.load(root / "problems" / "figure8.toml").with_controller(kind).with_duration(2.0)
        r = h.track(p)
        states, thrusts = _columns(r, h.STATE_NAMES), _columns(r, h.THRUST_NAMES)
        c = h.Controller(p)
        assert c.name == kind
        rate = 1.0 / p.control_period
        for k in range(len(states)):
            out = c.step(k / rate, states[k]).thrusts
            assert np.array_equal(out, thrusts[k]), (kind, k)
    with pytest.raises(ValueError, match="Problem"):
        h.Controller("problems/figure8.toml")


def test_the_observer_finds_the_files_body_force(root):
    """Fed the states and commands `track` logged for hover_force_offset_free.toml (a
    body force of (1.2, -1.6, 0) N and a moment of 0.02 N m about z from 2 s on), the
    observer's estimate at the end is that force and moment to 1e-6 (measured 4e-12: the
    file's plant is the controller's model, so nothing else is left to estimate)."""
    p = h.Problem.load(root / "problems" / "hover_force_offset_free.toml")
    r = h.track(p)
    states, thrusts = _columns(r, h.STATE_NAMES), _columns(r, h.THRUST_NAMES)
    o = h.Observer(p)
    assert o.estimate(0.0) is None
    rate = 1.0 / p.control_period
    for k in range(len(states)):
        t = k / rate
        o.measure(t, states[k])
        o.command(t, thrusts[k])
    force, moment = o.estimate((len(states) - 1) / rate)
    assert np.allclose(force, [1.2, -1.6, 0.0], rtol=0, atol=1e-6), force
    assert np.allclose(moment, [0.0, 0.0, 0.02], rtol=0, atol=1e-6), moment
    with pytest.raises(ValueError, match="x"):
        o.measure(0.0, [0.0] * 11)
    with pytest.raises(ValueError, match="rotor: 7"):
        o.rotor_failed(1.0, 7)


def _python_loop(p):
    """`track`'s loop assembled in Python from the pieces: the plant, its sensors (their
    readings delivered when they arrive), the EKF, the controller; the file's events told
    to each as `track` tells them. The true states and the commands, per step."""
    plant, sensors, ekf, ctl = h.Plant(p), h.Sensors(p), h.Ekf(p), h.Controller(p)
    rate = 1.0 / p.control_period
    steps = int(round(p.duration * rate))
    per = int(round(p.control_period / 0.002))
    dt = p.control_period / per
    in_flight = []

    def sense(t):
        in_flight.extend(sensors.sample(t, plant))
        waiting = []
        for r in in_flight:
            if r[2] <= t + 1e-9:
                ekf.reading(r)
            else:
                waiting.append(r)
        in_flight[:] = waiting

    # The filter joins the loop: the controller assumes its disturbance from the start.
    ctl.set_disturbance(*ekf.disturbance())
    sense(0.0)
    xs, us = [], []
    for k in range(steps):
        t = k / rate
        for e in plant.apply_events(t):
            if "rotor_failure" in e:
                ctl.rotor_failed(e["rotor_failure"])
                ekf.rotor_failed(t, e["rotor_failure"])
            if "sensor_outage" in e:
                sensors.set_available(e["sensor_outage"], False)
            if "sensor_resume" in e:
                sensors.set_available(e["sensor_resume"], True)
        ctl.prepare(t)
        est = ekf.estimate(t)
        u = ctl.feedback(est["state"]).thrusts
        xs.append(plant.state)
        us.append(u)
        ekf.command(t, u)
        ctl.set_disturbance(est["wind"], est["force"], est["moment"])
        for s in range(per):
            plant.step(u)
            sense((k * per + s + 1) * dt)
    return np.array(xs), np.array(us)


@pytest.mark.parametrize("file, duration", [("figure8_mocap.toml", 4.0), ("figure8_gnss_outage.toml", 12.0)])
def test_the_loop_assembled_in_python_is_tracks(root, file, duration):
    """Plant, Sensors, Ekf and Controller, put together by hand, fly `track`'s flight bit
    for bit: motion capture, and GNSS through its outage and its return."""
    p = h.Problem.load(root / "problems" / file).with_solver("riccati").with_duration(duration)
    xs, us = _python_loop(p)
    r = h.track(p)
    assert np.array_equal(xs, _columns(r, h.STATE_NAMES))
    assert np.array_equal(us, _columns(r, h.THRUST_NAMES))


def test_the_pieces_refuse_bad_input_by_name(root):
    p = h.Problem.load(root / "problems" / "figure8_mocap.toml")
    plant, ekf = h.Plant(p), h.Ekf(p)
    with pytest.raises(ValueError, match="thrusts"):
        plant.step([1.0] * 5)
    with pytest.raises(ValueError, match="rotor: 0"):
        plant.rotor_failed(0)
    with pytest.raises(ValueError, match="sensor: .lidar."):
        ekf.reading(("lidar", 0.0, 0.0, [0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="not a fix"):
        ekf.fix("imu", 0.0, 0.0, [0.0] * 6)
    with pytest.raises(ValueError, match="arrives"):
        ekf.fix("position", 1.0, 0.5, [0.0, 0.0, 5.0])
    with pytest.raises(ValueError, match="no \\[sensors\\]"):
        h.Sensors(h.Problem.load(root / "problems" / "figure8.toml"))
    with pytest.raises(ValueError, match="estimator.kind"):
        h.Ekf(h.Problem.load(root / "problems" / "figure8.toml"))
    # A fix on the plant's truth, and the estimate's covariance is the filter's.
    ekf.imu(0.002, 0.002, [0.0, 0.0, 0.0], plant.specific_force())
    ekf.fix("position", 0.002, 0.002, plant.state[:3])
    est = ekf.estimate(0.02)
    cov = est["covariance"]
    assert cov.shape == (12, 12) and np.allclose(cov, cov.T) and np.all(np.diag(cov) > 0)
