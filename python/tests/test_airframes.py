"""Vehicles of other rotor counts from Python: a problem of 4, 8 or 12 rotors flies in
`track`, its reference and start have one thrust per rotor, and `Mpc(problem)` is the
controller `track` flew. Checked against the model's own equations integrated here (the
plant) and differentiated here (the reference), and against `track`'s log."""

import numpy as np
import pytest

import hexa_mpc as h

WIND = np.array([2.0, 0.0, 0.0])


def _quad(root):
    """The quad-X figure-8 for 3 s without its turbulence: the plant's wind is then the
    mean wind, which the Python integration below can apply."""
    text = (root / "problems" / "quad_x_figure8.toml").read_text()
    text = text.replace("duration = 24.0", "duration = 3.0").replace("turbulence = 0.2", "turbulence = 0.0")
    return h.Problem.from_toml(text, "quad")


def _columns(result, names):
    col = {c: i for i, c in enumerate(result.columns)}
    return result.data[:, [col[n] for n in names]]


def _thrusts(n):
    return [f"T{i}" for i in range(1, n + 1)]


def _rk4(model, x, thrusts, dt, steps):
    for _ in range(steps):
        k1 = model.f(x, thrusts, wind=WIND)
        k2 = model.f(x + 0.5 * dt * k1, thrusts, wind=WIND)
        k3 = model.f(x + 0.5 * dt * k2, thrusts, wind=WIND)
        k4 = model.f(x + dt * k3, thrusts, wind=WIND)
        x = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def test_a_quadrotor_flies_as_its_model_says(root):
    """`track` on a quad-X: four thrust columns, and each logged state is the one before
    it integrated here (RK4 of `Model(airframe="quad_x").f`, ten 2 ms steps with the
    logged thrusts and the file's wind) to 1e-9 (states of order 10; the two RK4s differ
    in the order of their sums, about 1e-15 a step)."""
    p = _quad(root)
    assert p.rotor_count == 4
    r = h.track(p)
    assert "T4" in r.columns and "T5" not in r.columns
    states, thrusts = _columns(r, h.STATE_NAMES), _columns(r, _thrusts(4))
    quad = h.Model(airframe="quad_x")
    worst = 0.0
    for k in range(0, len(states) - 1, 7):
        x = _rk4(quad, states[k], thrusts[k], 0.002, 10)
        worst = max(worst, np.abs(x - states[k + 1]).max())
    assert worst < 1e-9, worst
    # It tracks: the figure-8's second second within 5 cm.
    err = _columns(r, ["x", "y", "z"]) - _columns(r, ["x_ref", "y_ref", "z_ref"])
    assert np.linalg.norm(err[100:], axis=1).max() < 0.05


def test_the_reference_of_a_quadrotor_is_a_trajectory_of_its_model(root):
    """The reference's state and thrusts (4) satisfy the quad's model in the told wind:
    f(x_ref, T_ref) against a central difference of x_ref (step 1e-4 s: truncation about
    1e-8 on the figure-8's derivatives), to 1e-6; the start has one thrust per rotor,
    the hover's m g / 4 at rest."""
    p = _quad(root)
    quad = h.Model(airframe="quad_x")
    x0, u0 = p.initial
    assert u0.shape == (4,)
    assert np.allclose(u0, quad.hover()[1], rtol=1e-12)
    dt = 1e-4
    for t in (0.7, 2.3, 5.1):
        x, u = p.reference(t)
        assert u.shape == (4,)
        fd = (p.reference(t + dt)[0] - p.reference(t - dt)[0]) / (2 * dt)
        assert np.abs(quad.f(x, u, wind=WIND) - fd).max() < 1e-6, t


@pytest.mark.parametrize(
    "file, count, failure",
    [("quad_x_figure8.toml", 4, None), ("octo_two_failures.toml", 8, (400, 1)), ("coax_x12_figure8.toml", 12, None)],
)
def test_mpc_of_a_problem_of_any_count_is_the_controller_track_flies(root, file, count, failure):
    """`Mpc(problem)` of a quad, an octo (told its rotor failure at the step the file's
    event falls on) and twelve rotors commands the thrusts `track` logged on its logged
    states, bit for bit; its plan has one column per rotor."""
    p = h.Problem.load(root / "problems" / file).with_duration(8.4 if failure else 2.0)
    r = h.track(p)
    states, thrusts = _columns(r, h.STATE_NAMES), _columns(r, _thrusts(count))
    mpc = h.Mpc(p)
    assert mpc.rotor_count == count
    rate = 1.0 / p.control_period
    for k in range(len(states)):
        if failure and k == failure[0]:
            mpc.rotor_failed(failure[1])
        out = mpc.step(k / rate, states[k])
        assert out.plan_thrusts.shape[1] == count
        assert np.array_equal(out.thrusts, thrusts[k]), (k, out.thrusts, thrusts[k])
    if failure:
        assert np.all(thrusts[failure[0]:, failure[1] - 1] == 0.0)


def test_what_flies_six_rotors_only_refuses_another_count_by_name(root):
    p = h.Problem.load(root / "problems" / "quad_x_figure8.toml")
    for make in (h.Plant, h.Ekf, h.Observer, h.Reference.of):
        with pytest.raises(ValueError, match="the vehicle has 4 rotors: it flies six-rotor vehicles"):
            make(p)
    with pytest.raises(ValueError, match="the vehicle has 4 rotors"):
        h.sweep(p, 2)
    with pytest.raises(ValueError, match="the vehicle has 4 rotors"):
        h.fly(p, object())
    mpc = h.Mpc(p)
    with pytest.raises(ValueError, match="rotor: 5: must be within 1..4"):
        mpc.rotor_failed(5)
    with pytest.raises(ValueError, match=r"r: expected shape \[4\]"):
        p.with_weights(np.ones(12), np.ones(6))
    w = p.with_weights(np.ones(12), np.full(4, 0.02))
    assert w.rotor_count == 4


def test_an_mpc_for_a_reference_flies_any_model():
    """`Mpc.for_reference` with an octo's model commands eight thrusts, at hover the
    model's hover thrusts (the reference starts at rest)."""
    octo = h.Model(airframe="octo_x")
    x, u = octo.hover([0.0, 0.0, 2.0])
    mpc = h.Mpc.for_reference({"kind": "hover", "position": [0.0, 0.0, 2.0]}, horizon=10, model=octo, solver="riccati")
    assert mpc.rotor_count == 8
    out = mpc.step(0.0, x)
    assert out.thrusts.shape == (8,)
    # At the reference with the reference's thrusts the QP's answer is the reference.
    assert np.abs(out.thrusts - u).max() < 1e-6, (out.thrusts, u)
