"""Flies hexa-mpc's controllers on RotorPy, MuJoCo and hexa-mpc's own plant, the same
scenarios on each, and prints the table of docs/simulators.md:

    python -m simulators.fly            (from examples/python, with hexa_mpc, rotorpy
                                         and mujoco installed; about 4 minutes)
    python -m simulators.fly --quick    (the figure-8 only)

Each scenario is a problem (a dict of problem-file tables, turbulence off: the other
simulators get the mean wind and its events only). The controller is built from it as
``track`` builds it and told what ``track`` tells it (the mean wind; a rotor failure at
its step; with the observer, the disturbance it estimates from the measured state).
"""

from __future__ import annotations

import argparse
import copy
import sys
from dataclasses import dataclass
from typing import Callable, Dict, List, Optional

import numpy as np

import hexa_mpc as h

from .mujoco_hexa import MujocoHexa
from .rotorpy_hexa import RotorPyHexa
from .vehicle import Vehicle

FIGURE8 = {"kind": "figure8", "center": [0.0, 0.0, 5.0], "size": [3.0, 1.5], "period": 12.0, "yaw": 0.0}

#: The scenarios: problem tables (the controller's section is filled in per run).
SCENARIOS: Dict[str, dict] = {
    # problems/figure8.toml without its turbulence.
    "figure8": {"sim": {"duration": 24.0, "dt": 0.002}, "trajectory": FIGURE8, "disturbance": {"wind": [2.0, 0.0, 0.0]}},
    # A 2 m circle in 2.9 s: 4.3 m/s, 9.4 m/s² centripetal, about 44° of tilt.
    "fast_circle": {
        "sim": {"duration": 12.0, "dt": 0.002},
        "trajectory": {"kind": "circle", "center": [0.0, 0.0, 5.0], "radius": 2.0, "period": 2.9, "yaw": 0.0},
        "initial": {"from": "reference"},
    },
    # Hover in a 3 m/s wind, a gust to 5 m/s at 4 s the controller is not told of.
    "hover_gust": {
        "sim": {"duration": 10.0, "dt": 0.002},
        "trajectory": {"kind": "hover", "position": [0.0, 0.0, 5.0], "yaw": 0.0},
        "disturbance": {"wind": [3.0, 0.0, 0.0]},
        "events": [{"at": 4.0, "wind": [5.0, 1.0, 0.0]}],
    },
    # problems/rotor_failure.toml without its turbulence: rotor 3 fails at 8 s.
    "rotor_failure": {
        "sim": {"duration": 24.0, "dt": 0.002},
        "trajectory": FIGURE8,
        "disturbance": {"wind": [2.0, 0.0, 0.0]},
        "events": [{"at": 8.0, "rotor_failure": 3}],
    },
}

#: The controllers: a name and its `[controller]` (and `[estimator]`) tables.
CONTROLLERS = {
    "mpc clarabel": {"controller": {"kind": "mpc", "rate": 50.0, "horizon": 20, "solver": "clarabel"}},
    "mpc riccati": {"controller": {"kind": "mpc", "rate": 50.0, "horizon": 20, "solver": "riccati"}},
    "lqr": {"controller": {"kind": "lqr", "rate": 50.0}},
    "mpc riccati + observer": {
        "controller": {"kind": "mpc", "rate": 50.0, "horizon": 20, "solver": "riccati"},
        "estimator": {"kind": "observer"},
    },
}


def problem(scenario: str, controller: str) -> h.Problem:
    tables = copy.deepcopy(SCENARIOS[scenario])
    tables.update(copy.deepcopy(CONTROLLERS[controller]))
    return h.Problem.from_dict(tables, name=f"{scenario}_{controller.replace(' ', '_').replace('+', 'and')}")


@dataclass
class Flight:
    rms: float
    second_half: float
    diverged: bool


def _errors(times: List[float], errors: List[float], duration: float, diverged: bool) -> Flight:
    e = np.asarray(errors)
    t = np.asarray(times)
    half = e[t >= duration / 2]
    rms = float(np.sqrt(np.mean(e**2))) if len(e) else float("nan")
    return Flight(rms, float(np.sqrt(np.mean(half**2))) if len(half) else float("nan"), diverged)


def fly_own(p: h.Problem) -> Flight:
    """hexa-mpc's own plant, through ``track``."""
    r = h.track(p)
    s = r.summary
    return Flight(s["rms_position_error_m"], s["rms_position_error_second_half_m"], s["diverged"])


def fly(p: h.Problem, tables: dict, make: Callable[[np.ndarray, np.ndarray, np.ndarray], object]) -> Flight:
    """`p`'s controller on the plant `make(x0, thrusts0, wind)` builds."""
    period = p.control_period
    duration = p.duration
    x0, u0 = p.initial
    wind = np.array(tables.get("disturbance", {}).get("wind", [0.0, 0.0, 0.0]), dtype=float)
    plant = make(x0, u0, wind)
    ctl = h.Controller(p)
    observer: Optional[h.Observer] = h.Observer(p) if "estimator" in tables else None
    events = sorted(tables.get("events", []), key=lambda e: e["at"])
    steps = int(round(duration / period))
    times, errors = [], []
    for k in range(steps):
        t = k / (1.0 / period)
        while events and events[0]["at"] <= t + 1e-9:
            e = events.pop(0)
            if "rotor_failure" in e:
                plant.fail(e["rotor_failure"])
                ctl.rotor_failed(e["rotor_failure"])
                if observer:
                    observer.rotor_failed(t, e["rotor_failure"])
            if "wind" in e:
                plant.set_wind(e["wind"])
        x = plant.state()
        if not np.all(np.isfinite(x)) or abs(x[7]) > 1.5 or x[2] < 0:
            return _errors(times, errors, duration, True)
        if observer:
            observer.measure(t, x)
        u = ctl.step(t, x).thrusts
        times.append(t)
        errors.append(float(np.linalg.norm(x[0:3] - p.reference(t)[0][0:3])))
        if observer:
            observer.command(t, u)
            est = observer.estimate(t)
            if est is not None:
                ctl.set_disturbance(wind=wind, force=est[0], moment=est[1])
        plant.advance(u, period)
    return _errors(times, errors, duration, False)


def plants(v: Vehicle) -> Dict[str, Callable]:
    return {
        "rotorpy": lambda x0, u0, w: RotorPyHexa(v, x0, u0, wind=w),
        "mujoco": lambda x0, u0, w: MujocoHexa(v, x0, wind=w),
    }


def table(scenarios: List[str], controllers: List[str]) -> List[dict]:
    v = Vehicle.of(h.Model())
    rows = []
    for sc in scenarios:
        for c in controllers:
            p = problem(sc, c)
            tables = {**SCENARIOS[sc], **CONTROLLERS[c]}
            row = {"scenario": sc, "controller": c, "own": fly_own(p)}
            for name, make in plants(v).items():
                row[name] = fly(p, tables, make)
            rows.append(row)
            print(_line(row), file=sys.stderr, flush=True)
    return rows


def _cell(f: Flight) -> str:
    if f.diverged:
        return "diverged"
    return f"{f.rms:.4f} / {f.second_half * 1000:.2f}"


def _line(row: dict) -> str:
    return f"| {row['scenario']} | {row['controller']} | {_cell(row['own'])} | {_cell(row['rotorpy'])} | {_cell(row['mujoco'])} |"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="the figure-8 only")
    a = ap.parse_args()
    scenarios = ["figure8"] if a.quick else list(SCENARIOS)
    print("| scenario | controller | own plant: RMS m / second half mm | RotorPy | MuJoCo |")
    print("|---|---|---|---|---|")
    for row in table(scenarios, list(CONTROLLERS)):
        print(_line(row))


if __name__ == "__main__":
    main()
