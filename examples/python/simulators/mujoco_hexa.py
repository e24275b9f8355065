"""The hexacopter in MuJoCo: a free body with the vehicle's mass and inertia, six thrust
actuators at the rotor sites (each a force along the site's z and its reaction torque
about it, through the actuator's gear), MuJoCo's own integrator (semi-implicit Euler at
1 ms). The air acts through an applied force and torque, recomputed every MuJoCo step from
the body's velocity: the model's linear drag on the air-relative velocity (and its
quadratic drag when the vehicle has one) and its rotational drag. A failed rotor's
actuator is cut (its control held at zero)."""

from __future__ import annotations

import mujoco
import numpy as np

from hexa_mpc import convert

from .vehicle import Vehicle


def mjcf(v: Vehicle, timestep: float) -> str:
    sites = "\n".join(
        f'      <site name="rotor{i + 1}" pos="{p[0]:.17g} {p[1]:.17g} {p[2]:.17g}" size="0.02"/>'
        for i, p in enumerate(v.positions)
    )
    ratio = v.k_torque / v.k_thrust
    actuators = "\n".join(
        f'    <general site="rotor{i + 1}" gear="0 0 1 0 0 {s * ratio:.17g}" '
        f'ctrllimited="true" ctrlrange="0 {v.t_max:.17g}"/>'
        for i, s in enumerate(v.spins)
    )
    ix, iy, iz = v.inertia
    return f"""<mujoco model="hexacopter">
  <option timestep="{timestep}" gravity="0 0 {-v.g:.17g}" density="0" viscosity="0"/>
  <worldbody>
    <body name="hexa">
      <freejoint/>
      <inertial pos="0 0 0" mass="{v.m:.17g}" diaginertia="{ix:.17g} {iy:.17g} {iz:.17g}"/>
{sites}
    </body>
  </worldbody>
  <actuator>
{actuators}
  </actuator>
</mujoco>"""


class MujocoHexa:
    """The vehicle in MuJoCo, started at hexa-mpc state `x0`, in a mean `wind` (E, m/s)."""

    def __init__(self, vehicle: Vehicle, x0, wind=(0.0, 0.0, 0.0), timestep: float = 1e-3):
        self.v = vehicle
        self.model = mujoco.MjModel.from_xml_string(mjcf(vehicle, timestep))
        self.data = mujoco.MjData(self.model)
        self.body = self.model.body("hexa").id
        self.wind = np.asarray(wind, dtype=float)
        self.failed = np.zeros(6, dtype=bool)
        p, q, v_world, w = convert.parts_of(x0, scalar_first=True)
        self.data.qpos[:] = np.concatenate([p, q])
        self.data.qvel[:] = np.concatenate([v_world, w])
        mujoco.mj_forward(self.model, self.data)

    def state(self) -> np.ndarray:
        d = self.data
        return convert.state_from(d.qpos[0:3], d.qpos[3:7], d.qvel[0:3], d.qvel[3:6], scalar_first=True)

    def _air(self) -> None:
        """The drag force and torque for this step (world frame, at the body's centre)."""
        d, v = self.data, self.v
        r = d.xmat[self.body].reshape(3, 3)
        air_world = d.qvel[0:3] - self.wind
        air_body = r.T @ air_world
        force_body = -v.kt * air_body - 0.5 * v.rho * v.drag_area * np.abs(air_body) * air_body
        torque_body = -v.kr * d.qvel[3:6]
        d.xfrc_applied[self.body, 0:3] = r @ force_body
        d.xfrc_applied[self.body, 3:6] = r @ torque_body

    def advance(self, thrusts, duration: float) -> None:
        """Holds `thrusts` (6, N) for `duration` s."""
        ctrl = np.where(self.failed, 0.0, np.asarray(thrusts, dtype=float))
        self.data.ctrl[:] = ctrl
        steps = int(round(duration / self.model.opt.timestep))
        for _ in range(steps):
            self._air()
            mujoco.mj_step(self.model, self.data)

    def set_wind(self, wind) -> None:
        self.wind = np.asarray(wind, dtype=float)

    def fail(self, rotor: int) -> None:
        """Rotor `rotor` (1 to 6) is cut."""
        self.failed[rotor - 1] = True
