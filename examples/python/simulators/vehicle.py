"""What both bridges read of the vehicle: hexa-mpc's parameters and its rotor table (from
the wrench map: a rotor at (x, y) thrusting along z_B gives the moments (y T, -x T) and a
reaction torque s (k_Q/k_T) T)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import hexa_mpc as h


@dataclass(frozen=True)
class Vehicle:
    m: float
    g: float
    inertia: np.ndarray  # diagonal, kg m²
    positions: np.ndarray  # 6 × 3, B, m
    spins: np.ndarray  # 6, the reaction torque's sign
    k_thrust: float  # N s²
    k_torque: float  # N m s²
    kt: float  # linear drag, N s/m
    kr: float  # rotational drag, N m s/rad
    drag_area: np.ndarray  # C_D A per body axis, m² (quadratic drag; 0: off)
    rho: float
    t_max: float

    @classmethod
    def of(cls, model: h.Model) -> "Vehicle":
        p = model.params
        w = model.wrench_map()
        positions = np.column_stack([-w[2], w[1], np.zeros(6)])
        k_thrust = p["rho"] * p["ct"] * p["A"] * p["R"] ** 2
        k_torque = p["rho"] * p["cq"] * p["A"] * p["R"] ** 3
        return cls(
            m=p["m"],
            g=p["g"],
            inertia=np.array([p["jx"], p["jy"], p["jz"]]),
            positions=positions,
            spins=np.sign(w[3]),
            k_thrust=k_thrust,
            k_torque=k_torque,
            kt=p["kt"],
            kr=p["kr"],
            drag_area=np.array(p["drag_area"], dtype=float),
            rho=p["rho"],
            t_max=p["t_max"],
        )

    @property
    def hover_speed(self) -> float:
        """Rotor speed in hover, rad/s."""
        return float(np.sqrt(self.m * self.g / 6 / self.k_thrust))
