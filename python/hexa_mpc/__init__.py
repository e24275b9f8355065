"""hexa-mpc from Python: the hexacopter model, LQR, the LTV-MPC and closed-loop
simulation, NumPy arrays in and out. SI units throughout: m, m/s, rad, rad/s, N, s.

A thin layer over the Rust library (``hexa_mpc._core``): every value goes through the same
checks as a problem file, and every error the library reports is a ``ValueError`` with the
one-line message the ``hexa-mpc`` command prints.

State order (12): x, y, z (position in E, m), u, v, w (velocity in B, m/s), phi, theta, psi
(Euler angles, rad), p, q, r (body rates, rad/s). Inputs (6): rotor thrusts T1..T6, N.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np
from numpy.typing import ArrayLike

from . import _core

__version__ = _core.__version__

__all__ = [
    "Controller",
    "Ekf",
    "Model",
    "Mpc",
    "MpcConfig",
    "Reference",
    "Observer",
    "Plant",
    "Sensors",
    "Problem",
    "TrackResult",
    "SweepResult",
    "lqr",
    "dare",
    "fly",
    "track",
    "sweep",
    "merge",
    "STATE_NAMES",
    "THRUST_NAMES",
]

#: The state's entries in order, and the thrusts': the Rust library's own names.
STATE_NAMES: Tuple[str, ...] = tuple(_core.STATE_NAMES)
THRUST_NAMES: Tuple[str, ...] = tuple(_core.THRUST_NAMES)


def _arr(a: Any) -> np.ndarray:
    """A float64 C-contiguous view (no copy when `a` already is one)."""
    return np.ascontiguousarray(a, dtype=np.float64)


def _opt(a: Any) -> Optional[np.ndarray]:
    return None if a is None else _arr(a)


class Model:
    """The vehicle model of docs/model.md. ``Model(m=4.4, ...)``: keyword arguments are the keys
    of a problem file's ``[vehicle]`` table (defaults: Table 1 of the paper). Any airframe
    of 4, 6, 8 or 12 rotors (``Model(airframe="quad_x")``, a ``rotors`` table) gives its
    model and `lqr`, and `Mpc.for_reference` flies it; `Reference`, `MpcConfig` and the
    loop's pieces take six-rotor models (a ValueError says so for another count)."""

    def __init__(self, **vehicle: Any) -> None:
        self._m = _core.Model(json.dumps(vehicle) if vehicle else None)

    @property
    def rotor_count(self) -> int:
        """The number of rotors n: the length of the thrust vectors and of B's columns."""
        return self._m.rotor_count()

    @property
    def params(self) -> Dict[str, Any]:
        """Every vehicle parameter, as the problem file spells it."""
        params: Dict[str, Any] = json.loads(self._m.params_json())
        return params

    def f(self, x: ArrayLike, thrusts: ArrayLike, wind: Optional[ArrayLike] = None, force: Optional[ArrayLike] = None, moment: Optional[ArrayLike] = None) -> np.ndarray:
        """State derivative f(x, T, d) (12,): wind in E (m/s), body force (N) and moment
        (N m) in B."""
        return self._m.f(_arr(x), _arr(thrusts), _opt(wind), _opt(force), _opt(moment))

    def jacobians(self, x: ArrayLike, thrusts: ArrayLike, wind: Optional[ArrayLike] = None, force: Optional[ArrayLike] = None, moment: Optional[ArrayLike] = None) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Analytic (A, B, Aw, E): df/dx (12×12), df/dT (12×n), df/d(wind) (12×3),
        df/d(body force, body moment) (12×6)."""
        return self._m.jacobians(_arr(x), _arr(thrusts), _opt(wind), _opt(force), _opt(moment))

    def discretise(self, x: ArrayLike, thrusts: ArrayLike, dt: float, wind: Optional[ArrayLike] = None) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Zero-order hold over dt (s) of the linearisation at (x, T): (Ad, Bd, drift)."""
        return self._m.discretise(_arr(x), _arr(thrusts), float(dt), _opt(wind))

    def hover(self, position: Optional[ArrayLike] = None, yaw: float = 0.0) -> Tuple[np.ndarray, np.ndarray]:
        """(x, thrusts) of hover at `position` (m, E) with heading `yaw` (rad)."""
        return self._m.hover(_opt(position), float(yaw))

    def wrench_map(self) -> np.ndarray:
        """The 4 × n map from rotor thrusts (N) to the thrust along z_B (N; their sum for
        rotors along z_B) and roll, pitch, yaw moments (N m)."""
        return self._m.wrench_map()

    def force_moment_map(self) -> np.ndarray:
        """The whole 6 × n map from rotor thrusts (N) to the rotors' force (N) and moment
        (N m) in B; its first two rows (the force across z_B) are zero unless rotors are
        tilted (``cant``, a ``rotors`` table)."""
        return self._m.force_moment_map()

    def wrench(self, thrusts: ArrayLike) -> np.ndarray:
        """Thrust along z_B (N) and roll, pitch, yaw moments (N m) of the n rotor thrusts."""
        return self._m.wrench(_arr(thrusts))


def lqr(model: Model, q: ArrayLike, r: ArrayLike, dt: Optional[float] = None, yaw: float = 0.0) -> Tuple[np.ndarray, np.ndarray]:
    """(K, P) of the LQR about hover (T = T_hover − K δx); `q` (12) and `r` (n) are the
    diagonal weights; discrete for the ZOH at `dt` (s) if given, continuous otherwise."""
    return _core.lqr(model._m, _arr(q), _arr(r), None if dt is None else float(dt), float(yaw))


def dare(a: ArrayLike, b: ArrayLike, q: ArrayLike, r: ArrayLike) -> np.ndarray:
    """Stabilising solution P of the discrete algebraic Riccati equation."""
    return _core.dare(_arr(a), _arr(b), _arr(q), _arr(r))


class Problem:
    """A problem: what a problem file holds (docs/problem-files.md lists every key)."""

    def __init__(self, native: "_core.Problem") -> None:
        self._p = native

    @classmethod
    def load(cls, path: "os.PathLike[str] | str") -> "Problem":
        return cls(_core.Problem.load(os.fspath(path)))

    @classmethod
    def from_toml(cls, text: str, name: str = "problem") -> "Problem":
        return cls(_core.Problem.from_toml(text, name))

    @classmethod
    def from_dict(cls, tables: Dict[str, Any], name: str = "problem") -> "Problem":
        """The tables of a problem file as nested dicts (``{"trajectory": {...}, ...}``)."""
        return cls(_core.Problem.from_json(json.dumps(_plain(tables, "")), name))

    @property
    def name(self) -> str:
        return self._p.name

    @property
    def duration(self) -> float:
        """Simulated duration, s."""
        return self._p.duration

    @property
    def control_period(self) -> float:
        """The controller's period, s (1 / its rate)."""
        return self._p.control_period

    @property
    def rotor_count(self) -> int:
        """The number of rotors of the vehicle (4, 6, 8 or 12): the length of its thrust
        vectors. `track`, `Mpc`, `Controller`, `reference`, `initial` and `with_weights`
        take every count; the loop's pieces (`Plant`, `Sensors`, `Ekf`, `Observer`, `fly`),
        `Reference.of` and sweeps fly six rotors and refuse another count with a
        ValueError."""
        return self._p.rotor_count

    def with_solver(self, solver: str) -> "Problem":
        return Problem(self._p.with_solver(solver))

    def with_controller(self, controller: str) -> "Problem":
        """The same problem flown by another controller: ``"mpc"``, ``"lqr"``, ``"se3"``
        (the geometric SE(3) tracker), ``"cascade"`` (the PX4-style cascade) or
        ``"open-loop"``, with the gains of its ``[controller.<kind>]`` table."""
        return Problem(self._p.with_controller(controller))

    def with_horizon(self, horizon: int) -> "Problem":
        return Problem(self._p.with_horizon(int(horizon)))

    def with_duration(self, duration: float) -> "Problem":
        return Problem(self._p.with_duration(float(duration)))

    @property
    def initial(self) -> Tuple[np.ndarray, np.ndarray]:
        """The plant's start: its state (12) and the thrusts acting (one per rotor, N)."""
        return self._p.initial

    def reference(self, t: float) -> Tuple[np.ndarray, np.ndarray]:
        """The reference at time t (s): its state (12) and thrusts (one per rotor, N), as
        the problem's controller tracks it."""
        return self._p.reference(float(t))

    def with_weights(self, q: ArrayLike, r: ArrayLike) -> "Problem":
        """The controller's diagonal stage weights: `q` (12), `r` (one per rotor)."""
        return Problem(self._p.with_weights(_arr(q), _arr(r)))

    def __repr__(self) -> str:
        return f"Problem({self.name!r}, {self.duration} s)"


def _plain(v: Any, key: str) -> Any:
    """`v` as plain JSON values (NumPy arrays and scalars converted); a ValueError naming
    the key for anything a problem file cannot hold."""
    if isinstance(v, dict):
        out = {}
        for k, x in v.items():
            if not isinstance(k, str):
                raise ValueError(f"{key or '<tables>'}: key {k!r} is not a string")
            out[k] = _plain(x, f"{key}.{k}" if key else k)
        return out
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, (list, tuple)):
        return [_plain(x, f"{key}[{i}]") for i, x in enumerate(v)]
    if isinstance(v, np.generic):
        v = v.item()
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    raise ValueError(f"{key}: {type(v).__name__} is not a problem-file value")


class Reference:
    """A reference to track: a trajectory through the flatness map of a model, in a mean
    wind. ``Reference(model, {"kind": "figure8", ...})`` takes a ``[trajectory]`` table;
    `waypoints` takes arrays (a planner's output); `of` a problem's. ``at(t)`` samples it:
    a dict of ``state`` (12), ``thrusts`` (6), ``xdot`` (12), ``position`` (5 × 3:
    position and its first four derivatives, E) and ``yaw`` (heading, rate,
    acceleration)."""

    def __init__(self, model: "Model", trajectory: Dict[str, Any], wind: Optional[ArrayLike] = None) -> None:
        self._r = _core.Reference.from_json(model._m, json.dumps(_plain(trajectory, "trajectory")), _opt(wind))

    @classmethod
    def _of(cls, native: "_core.Reference") -> "Reference":
        r = cls.__new__(cls)
        r._r = native
        return r

    @classmethod
    def waypoints(
        cls,
        model: "Model",
        times: ArrayLike,
        positions: ArrayLike,
        yaw: float = 0.0,
        headings: Optional[ArrayLike] = None,
        velocities: Optional[ArrayLike] = None,
        accelerations: Optional[ArrayLike] = None,
        wind: Optional[ArrayLike] = None,
    ) -> "Reference":
        """Through `positions` (n × 3, E, m) at `times` (s), heading `yaw` or one of
        `headings` per point; with `velocities` and `accelerations` (n × 3) the path passes
        each point with them, as given."""
        return cls._of(
            _core.Reference.waypoints(
                model._m, _arr(times), _arr(positions), float(yaw), _opt(headings), _opt(velocities),
                _opt(accelerations), _opt(wind),
            )
        )

    @classmethod
    def of(cls, problem: "Problem") -> "Reference":
        """The reference `problem`'s controller tracks."""
        return cls._of(_core.Reference.of_problem(problem._p))

    def at(self, t: float) -> Dict[str, Any]:
        return self._r.at(float(t))


class MpcConfig:
    """The MPC's settings, checked as the library checks them: `horizon` stages of
    `period` s, the weights `q` (12) and `r` (6) (absent: the documented defaults), the QP
    backend `solver` (``clarabel``, ``riccati``, ``osqp`` where built), ``max_tilt``
    (rad), ``max_slew`` (N/s), a ``deadline`` with its ``iteration_time`` (s), and
    ``verify`` (check every answer's KKT residuals)."""

    def __init__(
        self,
        horizon: int = 20,
        period: float = 0.02,
        q: Optional[ArrayLike] = None,
        r: Optional[ArrayLike] = None,
        solver: str = "clarabel",
        max_tilt: Optional[float] = None,
        max_slew: Optional[float] = None,
        deadline: Optional[float] = None,
        iteration_time: Optional[float] = None,
        verify: bool = False,
    ) -> None:
        self._c = _core.MpcConfig(
            int(horizon), float(period), _opt(q), _opt(r), solver, max_tilt, max_slew, deadline, iteration_time,
            bool(verify),
        )

    @property
    def horizon(self) -> int:
        return self._c.horizon

    @property
    def period(self) -> float:
        return self._c.period

    @property
    def solver(self) -> str:
        return self._c.solver

    @property
    def iteration_budget(self) -> Optional[int]:
        return self._c.iteration_budget


class Mpc:
    """The LTV-MPC, stepped from Python.

    ``Mpc(model, reference, horizon=20, period=0.02, weights=None, solver="clarabel")``
    (see `for_reference`), or ``Mpc(problem)``: the MPC a problem's ``[controller]``
    describes.
    """

    def __init__(
        self,
        model: "Model | Problem",
        reference: "Optional[Dict[str, Any] | Reference]" = None,
        config: "Optional[MpcConfig]" = None,
        horizon: int = 20,
        period: float = 0.02,
        weights: Optional[Dict[str, Any]] = None,
        solver: str = "clarabel",
        **controller: Any,
    ) -> None:
        if isinstance(model, Problem):
            if reference is not None:
                raise ValueError("Mpc(problem): the problem holds the reference already")
            self._c = _core.Mpc(model._p)
            return
        if isinstance(reference, Reference):
            if not isinstance(config, MpcConfig):
                raise ValueError("Mpc(model, Reference, config): config must be an MpcConfig")
            self._c = _core.Mpc.from_settings(model._m, reference._r, config._c)
            return
        if reference is None:
            raise ValueError("Mpc(model, reference, ...): a reference ([trajectory] dict) is needed")
        if config is not None:
            raise ValueError("Mpc(model, dict, config): pass a Reference with an MpcConfig")
        self._c = Mpc.for_reference(reference, horizon, period, weights, solver, model, **controller)._c

    @classmethod
    def for_reference(
        cls,
        reference: Dict[str, Any],
        horizon: int = 20,
        period: float = 0.02,
        weights: Optional[Dict[str, Any]] = None,
        solver: str = "clarabel",
        model: Optional[Model] = None,
        **controller: Any,
    ) -> "Mpc":
        """An MPC tracking `reference` (a ``[trajectory]`` table: ``{"kind": "figure8",
        ...}``, or ``{"kind": "waypoints", "points": [[x, y, z], ...], "times": [...]}``
        for sampled positions), `period` (s) per stage, `weights` as
        ``[controller.weights]``; other keyword arguments are ``[controller]`` keys."""
        tables: Dict[str, Any] = {
            "sim": {"duration": max(1.0, 2 * horizon * period), "dt": _plant_step(period)},
            "trajectory": dict(reference),
            "controller": {
                "kind": "mpc",
                "rate": 1.0 / period,
                "horizon": horizon,
                "solver": solver,
                **controller,
            },
        }
        if weights is not None:
            tables["controller"]["weights"] = weights
        if model is not None:
            tables["vehicle"] = model.params
        return cls(Problem.from_dict(tables, name="mpc"))

    def step(self, t: float, x: ArrayLike) -> "MpcStep":
        """One control step at time t (s) from state x (12): the command and the plan.
        The same as ``prepare(t)`` then ``feedback(x)``."""
        return MpcStep._of(self._c.step(float(t), _arr(x)))

    def prepare(self, t: float) -> None:
        """The real-time step's first half at time t (s), before the state is measured:
        the stages linearised along the shifted plan from the predicted state, and the
        backend's preparation (Riccati: the whole backward recursion). Most of the step's
        work; run it while waiting for the measurement."""
        self._c.prepare(float(t))

    def feedback(self, x: ArrayLike) -> "MpcStep":
        """The second half, from the measured state x (12) to the command (Riccati: a
        forward pass and the checks when the prepared guess holds, ``stats
        ["prepared_held"]``). A ValueError without a ``prepare`` since the last one."""
        return MpcStep._of(self._c.feedback(_arr(x)))

    def rotor_failed(self, rotor: int) -> None:
        """Rotor `rotor` (1 to `rotor_count`, as problem files number them) gives no
        thrust from now on: the MPC plans with its bounds at zero from its next step (as
        ``track`` tells it at a ``rotor_failure`` event, before that step)."""
        self._c.rotor_failed(int(rotor))

    @property
    def rotor_count(self) -> int:
        """The number of rotors the controller commands: the length of its thrusts."""
        return self._c.rotor_count

    def set_disturbance(self, wind: Optional[ArrayLike] = None, force: Optional[ArrayLike] = None, moment: Optional[ArrayLike] = None) -> None:
        """The disturbance the MPC plans with from its next step, in place of the one it
        was told (the problem's mean wind): `wind` (3, E, m/s), `force` (3, B, N),
        `moment` (3, B, N m), each absent zero."""
        self._c.set_disturbance(_opt(wind), _opt(force), _opt(moment))

    @property
    def horizon(self) -> int:
        return self._c.horizon

    @property
    def backend(self) -> Optional[str]:
        return self._c.backend


class Controller(Mpc):
    """The controller a problem's ``[controller] kind`` asks for (``mpc``, ``lqr``,
    ``se3``, ``cascade``, ``open-loop``), built as ``track`` builds it and stepped as `Mpc`
    is (an LQR's ``prepare`` does nothing; its plan is empty)."""

    def __init__(self, problem: "Problem") -> None:  # noqa: D107
        if not isinstance(problem, Problem):
            raise ValueError("Controller(problem): a Problem is needed")
        self._c = _core.Mpc(problem._p, True)

    @classmethod
    def lqr(
        cls, model: "Model", reference: Reference, period: float = 0.02, q: Optional[ArrayLike] = None,
        r: Optional[ArrayLike] = None,
    ) -> "Controller":
        """The discrete LQR of `model` at `period` (s), weights `q` (12) and `r` (6)
        (absent: the documented defaults), about hover at the reference's initial yaw,
        tracking `reference`."""
        c = cls.__new__(cls)
        c._c = _core.Mpc.lqr(model._m, reference._r, float(period), _opt(q), _opt(r))
        return c

    @property
    def name(self) -> str:
        """``mpc``, ``lqr``, …"""
        return self._c.name


class Observer:
    """The disturbance observer a problem describes, fed from a loop outside hexa-mpc:
    ``measure(t, x)`` and ``command(t, thrusts)`` in, ``estimate(t)`` out (body force and
    moment, to tell the MPC with ``set_disturbance``), as ``track`` runs it with
    ``[estimator] kind = "observer"``."""

    def __init__(self, problem: "Problem") -> None:  # noqa: D107
        self._o = _core.Observer(problem._p)

    def measure(self, t: float, x: ArrayLike) -> None:
        """The state x (12) measured at time t (s)."""
        self._o.measure(float(t), _arr(x))

    def command(self, t: float, thrusts: ArrayLike) -> None:
        """The command (6, N) sent at time t (s)."""
        self._o.command(float(t), _arr(thrusts))

    def rotor_failed(self, t: float, rotor: int) -> None:
        """Rotor `rotor` (1 to 6) failed at time t (s)."""
        self._o.rotor_failed(float(t), int(rotor))

    def estimate(self, t: float) -> Optional[Tuple[np.ndarray, np.ndarray]]:
        """(force (3, B, N), moment (3, B, N m)) at time t, or None before any
        measurement."""
        return self._o.estimate(float(t))


class Plant:
    """The plant a problem describes (the nonlinear model with its wind, turbulence, body
    force and moment, rotor limits and lag), stepped from Python. ``apply_events(t)``
    applies the file's events due by t and returns them (dicts with the keys of
    ``[[events]]``) for the caller to tell its controller, estimator and sensors."""

    def __init__(self, problem: "Problem") -> None:  # noqa: D107
        self._p = _core.Plant(problem._p)

    @property
    def state(self) -> np.ndarray:
        """The true state (12)."""
        return self._p.state

    @property
    def thrusts(self) -> np.ndarray:
        """What the rotors give now (6, N)."""
        return self._p.thrusts

    @property
    def wind(self) -> np.ndarray:
        """The wind last felt, mean and turbulence (E, m/s)."""
        return self._p.wind

    def specific_force(self) -> np.ndarray:
        """What an accelerometer reads now (B, m/s²)."""
        return self._p.specific_force()

    def apply_events(self, t: float) -> List[Dict[str, Any]]:
        return self._p.apply_events(float(t))

    def step(self, thrusts: ArrayLike) -> None:
        """One plant step (the file's dt) with `thrusts` (6, N) commanded."""
        self._p.step(_arr(thrusts))

    def advance(self, thrusts: ArrayLike) -> None:
        """One control period with `thrusts` held."""
        self._p.advance(_arr(thrusts))

    def rotor_failed(self, rotor: int) -> None:
        self._p.rotor_failed(int(rotor))

    def set_disturbance(self, wind: Optional[ArrayLike] = None, force: Optional[ArrayLike] = None, moment: Optional[ArrayLike] = None) -> None:
        """The mean wind (E), body force and moment (B) from now on, each absent zero."""
        self._p.set_disturbance(_opt(wind), _opt(force), _opt(moment))


class Sensors:
    """The simulated sensors of a problem's ``[sensors]``: ``sample(t, plant)`` gives the
    readings taken at t, each ``(sensor, taken, arrives, values)``."""

    def __init__(self, problem: "Problem") -> None:  # noqa: D107
        self._s = _core.Sensors(problem._p)

    def sample(self, t: float, plant: Plant) -> List[Tuple[str, float, float, np.ndarray]]:
        return self._s.sample(float(t), plant._p)

    def set_available(self, sensor: str, available: bool) -> None:
        self._s.set_available(sensor, bool(available))


class Ekf:
    """The EKF a problem's sensors and ``[estimator]`` describe, as ``track`` flies it.
    ``estimate(t)`` is a dict: ``state``, ``wind``, ``force``, ``moment``, ``fused_t``,
    ``covariance`` (12 × 12), ``disturbance_sigma``; None once the filter's state has left
    the model's domain."""

    def __init__(self, problem: "Problem") -> None:  # noqa: D107
        self._e = _core.Ekf(problem._p)

    def reading(self, reading: Tuple[str, float, float, Any]) -> None:
        """A reading as `Sensors.sample` gives it."""
        sensor, taken, arrives, values = reading
        self._e.reading(sensor, float(taken), float(arrives), _arr(values))

    def imu(self, taken: float, arrives: float, gyro: ArrayLike, accel: ArrayLike) -> None:
        self._e.imu(float(taken), float(arrives), _arr(gyro), _arr(accel))

    def fix(self, sensor: str, taken: float, arrives: float, values: ArrayLike) -> None:
        """`sensor`: ``position``, ``velocity``, ``attitude`` (3 values), ``heading``,
        ``baro`` (1)."""
        self._e.fix(sensor, float(taken), float(arrives), _arr(np.atleast_1d(values)))

    def command(self, t: float, thrusts: ArrayLike) -> None:
        self._e.command(float(t), _arr(thrusts))

    def rotor_failed(self, t: float, rotor: int) -> None:
        self._e.rotor_failed(float(t), int(rotor))

    def disturbance(self) -> Optional[Tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """(wind, force, moment) the filter assumes now: what ``track`` tells the
        controller when the filter joins the loop, before its first step."""
        return self._e.disturbance()

    def estimate(self, t: float) -> Optional[Dict[str, Any]]:
        return self._e.estimate(float(t))


def _plant_step(period: float) -> float:
    """The largest plant step ≤ 2 ms that divides the control period."""
    k = max(1, int(np.ceil(period / 0.002 - 1e-9)))
    return period / k


@dataclass(frozen=True)
class MpcStep:
    """What one MPC step returns: `thrusts` (one per rotor, N), the plan's states
    (N+1 × 12) and thrusts (N × rotors), and the step's statistics (QP status,
    iterations, solve time, µs; whether the prepared work held for the measured state,
    whether stage 0 had to be linearised again at it, and ``deadline_exit``: whether the
    solve stopped at the deadline's iteration budget and its best iterate flew, with its
    ``kkt_residual``; ``active_changes``, the bound sides the answer holds or leaves
    against the shifted plan, as ``log.csv``'s ``qp_active_changes``)."""

    thrusts: np.ndarray
    plan_states: np.ndarray
    plan_thrusts: np.ndarray
    stats: Dict[str, Any]

    @classmethod
    def _of(cls, answer: Tuple[np.ndarray, np.ndarray, np.ndarray, str]) -> "MpcStep":
        thrusts, plan_x, plan_u, stats = answer
        return cls(thrusts, plan_x, plan_u, json.loads(stats))


class TrackResult:
    """A closed-loop flight: `summary` (the keys of ``summary.json``) and `log` (column →
    array, the columns of ``log.csv``: float64 arrays, then the word columns ``qp_status``,
    ``flown``, ``rotors``, ``clipped``, ``qp_path``, ``qp_iterations``,
    ``qp_active_changes`` as string
    arrays). `data` holds the numeric columns alone, as one steps × columns
    array."""

    def __init__(
        self,
        summary: Dict[str, Any],
        columns: List[str],
        data: np.ndarray,
        flags: "Sequence[Tuple[str, List[str]]]" = (),
    ) -> None:
        self.summary = summary
        self.data = data
        self.log = {c: data[:, i] for i, c in enumerate(columns)}
        for name, values in flags:
            self.log[name] = np.array(values, dtype=str)
        self.columns = list(columns) + [name for name, _ in flags]

    def to_pandas(self) -> Any:
        import pandas as pd  # type: ignore[import-untyped,unused-ignore]

        return pd.DataFrame({c: self.log[c] for c in self.columns})

    def to_polars(self) -> Any:
        import polars as pl  # type: ignore[import-not-found,unused-ignore]

        return pl.DataFrame({c: self.log[c] for c in self.columns})

    def __repr__(self) -> str:
        s = self.summary
        return f"TrackResult({s['problem']!r}, rms {s['rms_position_error_m']:.4f} m, {s['steps']} steps)"


def _problem(p: "Problem | os.PathLike[str] | str") -> Problem:
    return p if isinstance(p, Problem) else Problem.load(p)


def track(problem: "Problem | os.PathLike[str] | str") -> TrackResult:
    """Flies the closed loop on the nonlinear plant, as ``hexa-mpc track`` does. Releases
    the GIL while it flies."""
    summary, columns, data, flags = _core.track(_problem(problem)._p)
    return TrackResult(json.loads(summary), list(columns), data, list(flags))


def fly(problem: "Problem | os.PathLike[str] | str", controller: Any) -> TrackResult:
    """Flies `controller`, written in Python, inside the Rust closed loop of `problem`:
    its plant, sensors, estimator, delay and events, as ``track`` flies the file's own
    controller. `controller` has ``step(t, x) -> thrusts`` (6, N: clipped to the rotors'
    limits, counted as ``track`` counts clipping) and optionally ``prepare(t)`` (called
    before the state is measured), ``rotor_failed(rotor)`` (1 to 6) and
    ``set_disturbance(wind, force, moment)`` (the mean wind, or an estimator's
    disturbance). An exception it raises ends the flight and is raised again here. The
    GIL is released between its calls; the step's time in ``summary["step_us"]``
    includes the call into Python."""
    summary, columns, data, flags = _core.fly(_problem(problem)._p, controller)
    return TrackResult(json.loads(summary), list(columns), data, list(flags))


class SweepResult:
    """Rows of a sweep (or of one shard): `rows` are the lines of ``runs.csv`` (header
    first), `table` column → array."""

    def __init__(self, problem: str, control_period: float, rows: List[str]) -> None:
        self.problem = problem
        self.control_period = control_period
        self.rows = rows
        header = rows[0].split(",")
        values = [r.split(",") for r in rows[1:]]
        self.table = {
            c: np.array([_cell(v[i]) for v in values], dtype=float) for i, c in enumerate(header)
        }

    def csv(self) -> str:
        return "\n".join(self.rows) + "\n"

    def to_pandas(self) -> Any:
        """The table as a pandas DataFrame, one row per run (needs pandas)."""
        import pandas as pd  # type: ignore[import-untyped,unused-ignore]

        return pd.DataFrame(self.table)

    def aggregate(self) -> Dict[str, Any]:
        """``sweep.json`` of these rows."""
        agg: Dict[str, Any] = json.loads(_core.aggregate_rows(self.problem, self.control_period, self.rows))
        return agg


def _cell(s: str) -> float:
    if s in ("true", "false"):
        return float(s == "true")
    return float(s) if s else float("nan")


def sweep(
    problem: "Problem | os.PathLike[str] | str",
    runs: int,
    shard: Tuple[int, int] = (1, 1),
    jobs: Optional[int] = None,
) -> SweepResult:
    """Shard `shard` = (i, n) (1-based) of a `runs`-run Monte Carlo sweep over the
    problem's ``[sweep]`` ranges: the same rows ``hexa-mpc sweep --shard i/n`` writes.
    Releases the GIL while it flies."""
    p = _problem(problem)
    rows = _core.sweep_rows(p._p, int(runs), (int(shard[0]), int(shard[1])), jobs)
    period = _control_period(p)
    return SweepResult(p.name, period, list(rows))


def _control_period(p: Problem) -> float:
    return p._p.control_period


def merge(parts: Iterable[SweepResult], runs: Optional[int] = None) -> SweepResult:
    """The shards of one sweep joined, rows sorted by run index; refuses a run given twice
    and, with `runs`, a missing one."""
    parts = list(parts)
    if not parts:
        raise ValueError("merge: no shards given")
    first = parts[0]
    for p in parts[1:]:
        if p.problem != first.problem or p.control_period != first.control_period:
            raise ValueError(f"merge: a shard of {p.problem!r} among shards of {first.problem!r}")
    body = [r for p in parts for r in p.rows[1:]]
    body.sort(key=lambda r: int(r.split(",", 1)[0]))
    merged = SweepResult(first.problem, first.control_period, [first.rows[0]] + body)
    merged.aggregate()  # refuses duplicates
    if runs is not None and len(body) != runs:
        raise ValueError(f"merge: {len(body)} of {runs} runs present: give every shard")
    return merged
