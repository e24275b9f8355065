"""hexa-mpc's controllers flown on simulators written elsewhere (RotorPy, MuJoCo), each set
up as docs/model.md's hexacopter from the vehicle's parameters. See docs/simulators.md.
"""
