"""hexa-mpc's controllers flown on two simulators written elsewhere, RotorPy and MuJoCo,
each set up as docs/model.md's hexacopter (the bridges: examples/python/simulators/),
against the issue's targets:

- the figure-8 (MPC Clarabel and Riccati, LQR): RMS within 10 % of the own plant's, second
  half at most 2 mm (MPC) on each simulator; with the disturbance observer on, at most
  0.5 mm;
- the rotor failure: survived on each simulator where it is survived on the own plant.

The full table (every scenario and controller): `python -m simulators.fly` from
examples/python (docs/simulators.md).
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "examples" / "python"))

import hexa_mpc as h  # noqa: E402
from simulators.fly import CONTROLLERS, SCENARIOS, fly, fly_own, plants, problem  # noqa: E402
from simulators.vehicle import Vehicle  # noqa: E402

failures = []


def check(ok, what):
    print(f"  {'ok' if ok else 'FAILED'}: {what}")
    if not ok:
        failures.append(what)


v = Vehicle.of(h.Model())
for sc, controllers in [("figure8", list(CONTROLLERS)), ("rotor_failure", ["mpc riccati"])]:
    for c in controllers:
        p = problem(sc, c)
        tables = {**SCENARIOS[sc], **CONTROLLERS[c]}
        own = fly_own(p)
        for name, make in plants(v).items():
            f = fly(p, tables, make)
            label = f"{sc} / {c} / {name}: rms {f.rms:.4f} m (own {own.rms:.4f}), second half {f.second_half * 1e3:.2f} mm"
            if sc == "rotor_failure":
                check(f.diverged == own.diverged and not f.diverged, label + " (survived as on the own plant)")
                continue
            check(not f.diverged and abs(f.rms - own.rms) <= 0.10 * own.rms, label + " (RMS within 10 %)")
            if c.startswith("mpc"):
                limit = 0.5e-3 if "observer" in c else 2e-3
                check(f.second_half <= limit, f"{label} (second half <= {limit * 1e3:g} mm)")

print(f"simulators: {len(failures)} failed")
sys.exit(1 if failures else 0)
