"""The model, LQR and DARE bindings against the Rust results they wrap (the CLI's JSON,
bit for bit) and against independent references: CasADi's model (validation/hexamodel.py)
and python-control's LQR, at the validation's tolerances."""
import json
import subprocess

import numpy as np
import pytest

import hexa_mpc as h

Q = [50] * 3 + [5] * 3 + [5] * 3 + [0.5] * 3
R = [0.01] * 6


def state(seed):
    r = np.random.default_rng(seed)
    x = r.uniform(-1, 1, 12)
    x[6:8] *= 0.5
    return x, r.uniform(3, 9, 6), r.uniform(-3, 3, 3)


def test_jacobians_equal_the_cli_bit_for_bit(cli):
    m = h.Model()
    for seed in range(3):
        x, t, wind = state(seed)
        args = ["linearize", "--json"] + [f"--state={','.join(map(repr, x.tolist()))}", f"--thrust={','.join(map(repr, t.tolist()))}", f"--wind={','.join(map(repr, wind.tolist()))}"]
        ref = json.loads(subprocess.run([cli, *args], capture_output=True, text=True, check=True).stdout)
        a, b, _, e = m.jacobians(x, t, wind=wind)
        assert np.array_equal(m.f(x, t, wind=wind), np.array(ref["f"]))
        assert np.array_equal(a, np.array(ref["A"]))
        assert np.array_equal(b, np.array(ref["B"]))
        assert np.array_equal(e, np.array(ref["E"]))


def test_jacobians_match_casadi():
    from hexamodel import build

    model, _ = build()
    m = h.Model()
    worst = 0.0
    for seed in range(5):
        x, t, wind = state(seed)
        f, a, b = (np.array(v) for v in model(x, t, wind, np.zeros(3), np.zeros(3)))
        ours = m.jacobians(x, t, wind=wind)
        for mine, theirs in [(m.f(x, t, wind=wind), f.ravel()), (ours[0], a), (ours[1], b)]:
            worst = max(worst, np.max(np.abs(mine - theirs) / (1 + np.abs(theirs))))
    # The validation's bound for the same comparison (measured there: 1.8e-12).
    assert worst < 1e-9, worst


def test_jacobians_match_finite_differences():
    m = h.Model()
    x, t, wind = state(7)
    a, b, aw, _ = m.jacobians(x, t, wind=wind)
    eps = 1e-6
    for i in range(12):
        d = np.zeros(12)
        d[i] = eps
        fd = (m.f(x + d, t, wind=wind) - m.f(x - d, t, wind=wind)) / (2 * eps)
        assert np.allclose(a[:, i], fd, rtol=1e-6, atol=1e-7), i
    for i in range(3):
        d = np.zeros(3)
        d[i] = eps
        fd = (m.f(x, t, wind=wind + d) - m.f(x, t, wind=wind - d)) / (2 * eps)
        assert np.allclose(aw[:, i], fd, rtol=1e-6, atol=1e-7), i


def test_hover_is_an_equilibrium_and_the_wrench_balances_weight():
    m = h.Model(m=4.4)
    x, t = m.hover([1.0, 2.0, 3.0], yaw=0.3)
    assert np.abs(m.f(x, t)).max() < 1e-12
    assert m.wrench(t)[0] == pytest.approx(4.4 * m.params["g"], rel=1e-12)
    r = np.random.default_rng(1).uniform(0, 10, 6)
    assert np.allclose(m.wrench_map() @ r, m.wrench(r), rtol=1e-14, atol=1e-14)
    assert np.allclose(m.wrench_map()[0], 1.0)  # total thrust: the sum


def test_a_rotor_table_from_python_gives_the_wrench_of_its_geometry():
    """A tilted rotor table given as Python data: the model's 6 x 6 map is each rotor's
    force eta a and moment eta r x a + tau a, computed here with NumPy from the same
    table (tau = +k_Q/k_T clockwise, - counter-clockwise), and hover balances it."""
    rng = np.random.default_rng(7)
    rows, expect = [], np.zeros((6, 6))
    kappa = 1.037e-3 * 0.15 / 0.01458  # k_Q / k_T = C_Q R / C_T
    for i in range(6):
        a = i * np.pi / 3
        r = np.array([0.36 * np.cos(a), 0.36 * np.sin(a), rng.uniform(-0.05, 0.05)])
        axis = np.array([*rng.uniform(-0.3, 0.3, 2), 1.0])
        eta = rng.uniform(0.7, 1.0)
        spin = "cw" if i % 2 == 0 else "ccw"
        rows.append(dict(position=list(r), axis=list(axis), spin=spin, efficiency=eta))
        unit = axis / np.linalg.norm(axis)
        tau = kappa if spin == "cw" else -kappa
        expect[:3, i] = eta * unit
        expect[3:, i] = eta * np.cross(r, unit) + tau * unit
    m = h.Model(rotors=rows)
    assert np.allclose(m.force_moment_map(), expect, rtol=1e-12, atol=1e-14)
    assert np.allclose(m.wrench_map(), expect[2:], rtol=1e-12, atol=1e-14)
    x, t = m.hover()
    assert np.abs(m.f(x, t)).max() < 1e-10
    # The preset keys work the same way, and a bad row is named.
    assert np.abs(h.Model(cant=0.3).force_moment_map()[:2]).max() > 0.1
    with pytest.raises(ValueError, match="rotor 2 efficiency 1.5"):
        h.Model(rotors=[dict(rows[0])] + [dict(rows[1], efficiency=1.5)] + rows[2:])


def test_lqr_matches_python_control():
    import control

    m = h.Model()
    x, t = m.hover()
    for dt in [0.02, None]:
        k, p = h.lqr(m, Q, R, dt=dt)
        if dt is None:
            a, b, _, _ = m.jacobians(x, t)
            k_ref, p_ref, _ = control.lqr(a, b, np.diag(Q), np.diag(R))
        else:
            ad, bd, _ = m.discretise(x, t, dt)
            k_ref, p_ref, _ = control.dlqr(ad, bd, np.diag(Q), np.diag(R))
        # The validation's tolerance: 1e-6 relative, floor 1e-9 x the largest entry.
        for mine, ref in [(k, k_ref), (p, p_ref)]:
            assert np.allclose(mine, ref, rtol=1e-6, atol=1e-9 * np.abs(ref).max())


def test_any_rotor_count_gives_its_model_and_lqr_against_casadi_and_python_control():
    """A quadrotor, an X8 and a twelve-rotor table: f and B against CasADi's model of the
    same rotors, hover an equilibrium, the LQR against python-control; the typed
    settings refuse them by name."""
    import control
    from hexamodel import build, preset_rotors

    rows12 = [
        dict(position=[0.3 * np.cos(a), 0.3 * np.sin(a), 0.0], axis=[0.1 * np.sin(a), 0.0, 1.0], spin="cw" if k % 2 == 0 else "ccw")
        for k, a in enumerate(np.arange(12) * np.pi / 6)
    ]
    for m, count in [(h.Model(airframe="quad_x"), 4), (h.Model(airframe="coax_x8", coax_efficiency=0.8), 8), (h.Model(rotors=rows12), 12)]:
        assert m.rotor_count == count
        x, t = m.hover()
        assert t.shape == (count,) and np.abs(m.f(x, t)).max() < 1e-12
        assert m.force_moment_map().shape == (6, count)
        k, _ = h.lqr(m, Q, [0.01] * count, dt=0.02)
        ad, bd, _ = m.discretise(x, t, 0.02)
        k_ref, _, _ = control.dlqr(ad, bd, np.diag(Q), np.diag([0.01] * count))
        assert k.shape == (count, 12)
        assert np.allclose(k, k_ref, rtol=1e-6, atol=1e-9 * np.abs(k_ref).max())
    model, _ = build({"rotors": preset_rotors("quad_x")})
    quad = h.Model(airframe="quad_x")
    x, t, wind = state(3)
    t = t[:4]
    f, _, b = (np.array(v) for v in model(x, t, wind, np.zeros(3), np.zeros(3)))
    assert np.allclose(quad.f(x, t, wind=wind), f.ravel(), rtol=1e-9, atol=1e-12)
    assert np.allclose(quad.jacobians(x, t, wind=wind)[1], b, rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match="thrusts"):
        quad.f(x, np.ones(6))
    with pytest.raises(ValueError, match="4 rotors: it takes six-rotor models"):
        h.Reference(quad, {"kind": "hover", "position": [0, 0, 1]})


def test_dare_against_the_riccati_equation():
    r = np.random.default_rng(3)
    a = np.eye(4) + 0.1 * r.standard_normal((4, 4))
    b = r.standard_normal((4, 2))
    q, rr = np.eye(4), np.eye(2)
    p = h.dare(a, b, q, rr)
    res = a.T @ p @ a - p - a.T @ p @ b @ np.linalg.solve(rr + b.T @ p @ b, b.T @ p @ a) + q
    assert np.abs(res).max() < 1e-10 * np.abs(p).max()


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda m: m.f(np.zeros(3), np.ones(6)), "x: expected shape [12], got [3]"),
        (lambda m: m.f(np.zeros((12, 1)), np.ones(6)), "x: expected shape [12], got [12, 1]"),
        (lambda m: m.f(np.zeros(12), [1, 2, 3, np.nan, 5, 6]), "thrusts: entry 3 is NaN: must be finite"),
        (lambda m: m.f(np.zeros(12), ["a"] * 6), "could not convert string to float"),
        (lambda m: m.discretise(np.zeros(12), np.ones(6), -1.0), "dt: -1 s: must be a positive finite number"),
        (lambda m: h.lqr(m, [1] * 12, [0] * 6), "weights.thrust"),
        (lambda m: h.Model(m=-1.0), "vehicle:"),
        (lambda m: h.Model(mass=4.0), "unknown field `mass`"),
    ],
)
def test_bad_arrays_and_parameters_are_value_errors(call, message):
    with pytest.raises(ValueError, match=None) as e:
        call(h.Model())
    assert message in str(e.value), str(e.value)


def test_integer_and_float32_arrays_are_taken():
    m = h.Model()
    x, t = m.hover()
    assert np.array_equal(m.f(x.astype(np.float32), t), m.f(x, t))
    assert np.array_equal(m.f(np.zeros(12, dtype=int), t), m.f(np.zeros(12), t))


def test_a_rust_panic_is_a_python_exception():
    from hexa_mpc import _core

    with pytest.raises(BaseException) as e:
        _core._panic_for_test()
    assert type(e.value).__name__ == "PanicException"
    assert "hexa_mpc test panic" in str(e.value)
