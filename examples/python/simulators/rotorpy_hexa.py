"""The hexacopter in RotorPy (``rotorpy.vehicles.multirotor.Multirotor``): quaternion
attitude, world-frame velocity, rotor speeds behind a first-order motor lag, rotor drag at
each hub, SciPy's adaptive RK45 over each control period. The controller commands
thrusts; RotorPy turns them into rotor speeds (``cmd_motor_thrusts``) and its motor lag
delays them, which the controller does not know.

Sizing: thrust and reaction-torque coefficients k_T, k_Q from the vehicle; no parasitic
drag (the model's is the rotors'), and rotor drag k_d = k_z = k_t / (6 ω_hover), so that at
hover the six hubs' drag is the model's linear drag k_t V. Away from hover it scales with
rotor speed, and rotation gives the hubs airspeed too: RotorPy damps body rates through
rotor drag rather than through the model's k_r.

RotorPy 3.0's ``Multirotor`` takes any number of rotors, but two things in it assume four:
the allocation it builds at construction inverts a 4 × n matrix (``np.linalg.inv``), and
``Multirotor._pack_state`` packs into 20 entries (16 + 4 rotor speeds). Neither is
edited: the vehicle is built with a four-rotor placeholder table, then given the six
rotors (geometry, directions and a pseudo-inverse allocation, which the thrust command
does not use), and ``step`` is overridden with the base's integration and a packing
sized to the rotor count (``_unpack_state`` already slices to the end)."""

from __future__ import annotations

import numpy as np
import scipy.integrate
from numpy.linalg import norm
from rotorpy.vehicles.multirotor import Multirotor

from hexa_mpc import convert

from .vehicle import Vehicle

#: RotorPy's own motor time constant (its ``hummingbird_params``), s.
ROTORPY_MOTOR_TAU = 0.005


def _params(v: Vehicle, motor_tau: float, rotors: int) -> dict:
    k_d = v.kt / (6 * v.hover_speed)
    positions = v.positions if rotors == 6 else v.positions[:4]
    return {
        "mass": v.m,
        "Ixx": v.inertia[0],
        "Iyy": v.inertia[1],
        "Izz": v.inertia[2],
        "Ixy": 0.0,
        "Ixz": 0.0,
        "Iyz": 0.0,
        # Quadratic drag (N/(m/s)²) when the vehicle has one: ½ ρ C_D A per axis.
        "c_Dx": 0.5 * v.rho * v.drag_area[0],
        "c_Dy": 0.5 * v.rho * v.drag_area[1],
        "c_Dz": 0.5 * v.rho * v.drag_area[2],
        "num_rotors": rotors,
        "rotor_pos": {f"r{i + 1}": positions[i] for i in range(rotors)},
        "rotor_directions": v.spins[:rotors],
        "rotor_speed_min": 0.0,
        "rotor_speed_max": float(np.sqrt(v.t_max / v.k_thrust)),
        "k_eta": v.k_thrust,
        "k_m": v.k_torque,
        "k_d": k_d,
        "k_z": k_d,
        "k_h": 0.0,
        "k_flap": 0.0,
        "tau_m": motor_tau,
        "motor_noise_std": 0.0,
    }


class _Hexa(Multirotor):
    """``Multirotor`` with six rotors, built and stepped around its four-rotor assumptions."""

    def __init__(self, v: Vehicle, motor_tau: float):
        placeholder = _params(v, motor_tau, 4)
        placeholder["rotor_pos"] = {
            f"r{i}": np.array(p) for i, p in enumerate([[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]])
        }
        placeholder["rotor_directions"] = np.array([1, -1, 1, -1])
        super().__init__(placeholder, control_abstraction="cmd_motor_thrusts", aero=True)
        six = _params(v, motor_tau, 6)
        self.num_rotors = 6
        self.rotor_pos = six["rotor_pos"]
        self.rotor_dir = np.asarray(six["rotor_directions"], dtype=float)
        self.extract_geometry()
        k = self.k_m / self.k_eta
        self.f_to_TM = np.vstack(
            (
                np.ones((1, 6)),
                np.hstack([np.cross(self.rotor_pos[key], np.array([0, 0, 1])).reshape(-1, 1)[0:2] for key in self.rotor_pos]),
                (k * self.rotor_dir).reshape(1, -1),
            )
        )
        self.TM_to_f = np.linalg.pinv(self.f_to_TM)

    @staticmethod
    def pack(state: dict) -> np.ndarray:
        return np.concatenate([state["x"], state["v"], state["q"], state["w"], state["wind"], state["rotor_speeds"]])

    def step(self, state, control, t_step):
        """``Multirotor.step`` with the state packed to its length."""
        cmd = np.clip(self.get_cmd_motor_speeds(state, control), self.rotor_speed_min, self.rotor_speed_max)
        sol = scipy.integrate.solve_ivp(lambda t, s: self._s_dot_fn(t, s, cmd), (0.0, t_step), self.pack(state), **self.integrator_kwargs)
        out = Multirotor._unpack_state(sol["y"][:, -1].copy())
        out["q"] = out["q"] / norm(out["q"])
        return out


class RotorPyHexa:
    """The vehicle in RotorPy, started at hexa-mpc state `x0` with its rotors at the
    speeds of `thrusts0`, in a mean `wind` (E, m/s)."""

    def __init__(self, vehicle: Vehicle, x0, thrusts0, wind=(0.0, 0.0, 0.0), motor_tau: float = ROTORPY_MOTOR_TAU):
        self.v = vehicle
        self.sim = _Hexa(vehicle, motor_tau)
        p, q, v_world, w = convert.parts_of(x0)
        self.state_dict = {
            "x": p,
            "v": v_world,
            "q": q,
            "w": w,
            "wind": np.asarray(wind, dtype=float),
            "rotor_speeds": convert.speed_from_thrust(thrusts0, vehicle.k_thrust),
        }
        self.failed = np.zeros(6, dtype=bool)

    def state(self) -> np.ndarray:
        s = self.state_dict
        return convert.state_from(s["x"], s["q"], s["v"], s["w"])

    def advance(self, thrusts, duration: float) -> None:
        """Holds the command `thrusts` (6, N) for `duration` s (a failed rotor's is zero)."""
        cmd = np.where(self.failed, 0.0, np.clip(thrusts, 0.0, self.v.t_max))
        self.state_dict = self.sim.step(self.state_dict, {"cmd_motor_thrusts": cmd}, duration)

    def set_wind(self, wind) -> None:
        self.state_dict["wind"] = np.asarray(wind, dtype=float)

    def fail(self, rotor: int) -> None:
        self.failed[rotor - 1] = True
