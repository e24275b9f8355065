"""The conversions against SciPy's rotations and against hexa-mpc's own model."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import hexa_mpc as h
from hexa_mpc import convert

RNG = np.random.default_rng(7)
ANGLES = [RNG.uniform([-1.4, -1.4, -np.pi], [1.4, 1.4, np.pi]) for _ in range(50)]


@pytest.mark.parametrize("angles", ANGLES)
def test_euler_and_quaternions_agree_with_scipy(angles):
    phi, theta, psi = angles
    want = Rotation.from_euler("ZYX", [psi, theta, phi])
    assert np.allclose(convert.rotation(phi, theta, psi), want.as_matrix(), atol=1e-14)
    q = convert.quaternion_from_euler(phi, theta, psi)
    assert np.allclose(Rotation.from_quat(q).as_matrix(), want.as_matrix(), atol=1e-14)
    assert np.allclose(convert.euler_from_quaternion(want.as_quat()), angles, atol=1e-12)
    wxyz = convert.quaternion_from_euler(phi, theta, psi, scalar_first=True)
    assert np.allclose(convert.euler_from_quaternion(wxyz, scalar_first=True), angles, atol=1e-12)


def test_the_state_round_trips_and_its_velocity_is_the_models():
    m = h.Model()
    for angles in ANGLES[:10]:
        x = np.concatenate([RNG.normal(size=3), RNG.normal(size=3), angles, RNG.normal(size=3)])
        p, q, v_world, w = convert.parts_of(x)
        assert np.allclose(convert.state_from(p, q, v_world, w), x, atol=1e-12)
        # hexa-mpc's own f: the position's derivative is the world-frame velocity.
        xdot = m.f(x, [6.5] * 6)
        assert np.allclose(xdot[0:3], v_world, atol=1e-12)


def test_thrust_and_rotor_speed():
    k = h.Model().params["ct"] * 1.293 * 0.071 * 0.15**2
    # docs/model.md: hover 6.5373 N per rotor at 465.91 rad/s.
    assert convert.speed_from_thrust(4.0 * 9.806 / 6, k) == pytest.approx(465.91, abs=0.01)
    assert convert.thrust_from_speed(465.91, k) == pytest.approx(6.5373, abs=1e-3)
    assert convert.speed_from_thrust(-1.0, k) == 0.0
