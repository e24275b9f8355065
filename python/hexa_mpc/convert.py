"""Conversions between hexa-mpc's state and what other simulators keep.

hexa-mpc's state (docs/model.md): position in E (m), velocity in B (m/s), Z-Y-X Euler
angles (rad; ``R = Rz(psi) Ry(theta) Rx(phi)`` maps body vectors into E), body rates
(rad/s). E is z-up, B has z along the thrust. RotorPy and MuJoCo keep a unit quaternion
(RotorPy ``[x, y, z, w]``, MuJoCo ``[w, x, y, z]``) and the velocity in the world frame;
both are z-up with body rates in B, as here.
"""

from __future__ import annotations

from typing import Tuple

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "rotation",
    "euler_from_rotation",
    "quaternion_from_euler",
    "euler_from_quaternion",
    "state_from",
    "parts_of",
    "thrust_from_speed",
    "speed_from_thrust",
]


def rotation(phi: float, theta: float, psi: float) -> np.ndarray:
    """``R = Rz(psi) Ry(theta) Rx(phi)``: body vectors into E."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    return np.array(
        [
            [cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
            [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
            [-st, ct * sf, ct * cf],
        ]
    )


def euler_from_rotation(r: np.ndarray) -> np.ndarray:
    """(phi, theta, psi) of a rotation matrix, theta within ±pi/2."""
    theta = -np.arcsin(np.clip(r[2, 0], -1.0, 1.0))
    phi = np.arctan2(r[2, 1], r[2, 2])
    psi = np.arctan2(r[1, 0], r[0, 0])
    return np.array([phi, theta, psi])


def _matrix(q: np.ndarray) -> np.ndarray:
    """The rotation of a unit quaternion ``[w, x, y, z]``."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def euler_from_quaternion(q: ArrayLike, scalar_first: bool = False) -> np.ndarray:
    """(phi, theta, psi) of a unit quaternion, ``[x, y, z, w]`` (RotorPy, SciPy) or, with
    `scalar_first`, ``[w, x, y, z]`` (MuJoCo)."""
    qa = np.asarray(q, dtype=float)
    wxyz = qa if scalar_first else np.array([qa[3], qa[0], qa[1], qa[2]])
    return euler_from_rotation(_matrix(wxyz))


def quaternion_from_euler(phi: float, theta: float, psi: float, scalar_first: bool = False) -> np.ndarray:
    """The unit quaternion of Z-Y-X Euler angles, ``[x, y, z, w]`` or ``[w, x, y, z]``."""
    c = np.cos(np.array([phi, theta, psi]) / 2)
    s = np.sin(np.array([phi, theta, psi]) / 2)
    w = c[0] * c[1] * c[2] + s[0] * s[1] * s[2]
    x = s[0] * c[1] * c[2] - c[0] * s[1] * s[2]
    y = c[0] * s[1] * c[2] + s[0] * c[1] * s[2]
    z = c[0] * c[1] * s[2] - s[0] * s[1] * c[2]
    q = np.array([w, x, y, z])
    q = q if q[0] >= 0 else -q
    return q if scalar_first else np.array([q[1], q[2], q[3], q[0]])


def state_from(
    position: ArrayLike, quaternion: ArrayLike, velocity_world: ArrayLike, rates_body: ArrayLike, scalar_first: bool = False
) -> np.ndarray:
    """hexa-mpc's 12-state from a simulator's position (E), quaternion, world-frame
    velocity and body rates."""
    euler = euler_from_quaternion(quaternion, scalar_first)
    r = rotation(float(euler[0]), float(euler[1]), float(euler[2]))
    v_body = r.T @ np.asarray(velocity_world, dtype=float)
    return np.concatenate([np.asarray(position, dtype=float), v_body, euler, np.asarray(rates_body, dtype=float)])


def parts_of(x: ArrayLike, scalar_first: bool = False) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The inverse of `state_from`: (position, quaternion, world-frame velocity, body rates)."""
    xa = np.asarray(x, dtype=float)
    phi, theta, psi = (float(v) for v in xa[6:9])
    r = rotation(phi, theta, psi)
    q = quaternion_from_euler(phi, theta, psi, scalar_first=scalar_first)
    return xa[0:3].copy(), q, r @ xa[3:6], xa[9:12].copy()


def thrust_from_speed(speed: ArrayLike, k_thrust: float) -> np.ndarray:
    """Thrust (N) of rotor speed (rad/s): ``k_T ω²``."""
    out: np.ndarray = k_thrust * np.asarray(speed, dtype=float) ** 2
    return out


def speed_from_thrust(thrust: ArrayLike, k_thrust: float) -> np.ndarray:
    """Rotor speed (rad/s) that gives thrust (N, negative taken as zero)."""
    out: np.ndarray = np.sqrt(np.maximum(np.asarray(thrust, dtype=float), 0.0) / k_thrust)
    return out
