"""docs/model.md rebuilt in CasADi symbolics, independently of the Rust code.

Everything here is written from docs/model.md's equations as printed (component by
component), so a transcription error on either side shows up as a mismatch.
"""
import math

import casadi as ca

TABLE1 = dict(m=4.0, g=9.806, l=0.36, rho=1.293, R=0.15, A=0.071, jx=3.8e-3, jy=3.8e-3,
              jz=7.1e-3, kt=4.8e-2, kr=6.4e-4, cq=1.037e-3, ct=0.01458, t_max=13.0, t_min=0.0,
              drag_area=(0.0, 0.0, 0.0))


def preset_rotors(airframe="hexa", l=0.36, kappa=None, cant=0.0, lower=1.0):
    """A preset's rotor table as docs/model.md describes it: (position, axis, signed torque
    per thrust, efficiency) per rotor, written from the page's words, not from the Rust."""
    if kappa is None:
        kappa = TABLE1["cq"] * TABLE1["R"] / TABLE1["ct"]
    if airframe in ("hexa", "hexa_x"):
        # The paper's numbering by angle from +x_B: 2, 6, 3, 1, 5, 4 at 0, 60, ..., 300 deg.
        angle = {2: 0, 6: 60, 3: 120, 1: 180, 5: 240, 4: 300}
        spin = {1: 1, 2: -1, 3: -1, 4: 1, 5: -1, 6: 1}
        turn = 30 if airframe == "hexa_x" else 0
        rows = [(l, angle[i] + turn, 0.0, spin[i], 1.0) for i in range(1, 7)]
    elif airframe in ("quad_x", "quad_plus", "octo_x"):
        # Rotor 1 on the first arm, counter-clockwise round the frame, spins from cw on.
        n, first = {"quad_x": (4, 45), "quad_plus": (4, 0), "octo_x": (8, 22.5)}[airframe]
        rows = [(l, first + 360 / n * k, 0.0, 1 if k % 2 == 0 else -1, 1.0) for k in range(n)]
    elif airframe == "coax_y6":
        rows = []
        for arm in (60, 180, 300):
            rows += [(l, arm, l / 8, 1, 1.0), (l, arm, -l / 8, -1, lower)]
    elif airframe == "coax_x8":
        # Upper rotors cw, ccw, cw, ccw by arm; each lower one turns against its upper one.
        rows = []
        for k, arm in enumerate((45, 135, 225, 315)):
            s = 1 if k % 2 == 0 else -1
            rows += [(l, arm, l / 8, s, 1.0), (l, arm, -l / 8, -s, lower)]
    else:
        raise ValueError(airframe)
    table = []
    for radius, deg, z, s, eta in rows:
        a = math.radians(deg)
        r = (radius * math.cos(a), radius * math.sin(a), z)
        tangent = (-math.sin(a), math.cos(a), 0.0)
        axis = (s * math.sin(cant) * tangent[0], s * math.sin(cant) * tangent[1], math.cos(cant))
        table.append((r, axis, s * kappa, eta))
    return table


def build(params=None):
    """Returns a CasADi Function (x[12], T[n], wind[3], force[3], moment[3]) -> (f, A, B),
    n the rotor table's length (6 without one)."""
    x, T, wind, Fd, Md, f, _, p = _expressions(params)
    A = ca.jacobian(f, x)
    B = ca.jacobian(f, T)
    return ca.Function("model", [x, T, wind, Fd, Md], [f, A, B]), p


def build_estimation(params=None):
    """Returns a CasADi Function (x, T, wind, force, moment) -> (E, a, dA/dV): the
    disturbance columns E = df/d(F_d, M_d) (12 x 6), the accelerometer's specific force
    in B (the non-gravitational force over the mass: thrust, drag, body force) and its
    Jacobian in the body velocity (3 x 3)."""
    x, T, wind, Fd, Md, f, a, p = _expressions(params)
    E = ca.jacobian(f, ca.vertcat(Fd, Md))
    dA = ca.jacobian(a, x[3:6])
    return ca.Function("estimation", [x, T, wind, Fd, Md], [E, a, dA]), p


def _expressions(params):
    p = dict(TABLE1)
    p.update(params or {})
    x = ca.SX.sym("x", 12)
    T = ca.SX.sym("T", len(p["rotors"]) if p.get("rotors") is not None else 6)
    wind = ca.SX.sym("wind", 3)
    Fd = ca.SX.sym("Fd", 3)
    Md = ca.SX.sym("Md", 3)
    u, v, w = x[3], x[4], x[5]
    ph, th, ps = x[6], x[7], x[8]
    pp, q, r = x[9], x[10], x[11]
    m, g, l = p["m"], p["g"], p["l"]
    jx, jy, jz = p["jx"], p["jy"], p["jz"]
    kt, kr = p["kt"], p["kr"]
    kT = p["rho"] * p["ct"] * p["A"] * p["R"] ** 2
    kQ = p["rho"] * p["cq"] * p["A"] * p["R"] ** 3
    cf, sf = ca.cos(ph), ca.sin(ph)
    ct, st = ca.cos(th), ca.sin(th)
    cs, ss = ca.cos(ps), ca.sin(ps)
    # R = Rz(psi) Ry(theta) Rx(phi), as docs/model.md prints it.
    Rm = ca.vertcat(
        ca.horzcat(cs * ct, cs * st * sf - ss * cf, cs * st * cf + ss * sf),
        ca.horzcat(ss * ct, ss * st * sf + cs * cf, ss * st * cf - cs * sf),
        ca.horzcat(-st, ct * sf, ct * cf),
    )
    V = ca.vertcat(u, v, w)
    Va = V - Rm.T @ wind
    ua, va, wa = Va[0], Va[1], Va[2]
    # Optional quadratic drag (docs/model.md's extensions), zero for Table 1.
    c = [0.5 * p["rho"] * a for a in p["drag_area"]]
    nVa = ca.sqrt(ua ** 2 + va ** 2 + wa ** 2 + 1e-300)
    quad = [c[0] * nVa * ua / m, c[1] * nVa * va / m, c[2] * nVa * wa / m]
    if p.get("rotors") is None:
        # docs/model.md's moment formulas of the paper's hexacopter, as printed.
        sumT = T[0] + T[1] + T[2] + T[3] + T[4] + T[5]
        s3 = math.sqrt(3.0)
        Mx = s3 / 2 * l * (T[2] - T[3] - T[4] + T[5])
        My = 0.5 * l * (2 * T[0] - 2 * T[1] + T[2] - T[3] + T[4] - T[5])
        Mz = (kQ / kT) * (T[0] - T[1] - T[2] + T[3] - T[4] + T[5])
        rotor_force = ca.vertcat(0, 0, sumT)
    else:
        # A rotor table: rotor i gives the force eta_i a_i T_i and the moment
        # (eta_i r_i x a_i + tau_i a_i) T_i (docs/model.md, "Airframes").
        rotor_force = ca.SX.zeros(3)
        moment = ca.SX.zeros(3)
        for i, (hub, axis, tau, eta) in enumerate(p["rotors"]):
            rv, av = ca.DM(hub), ca.DM(axis)
            rotor_force += eta * av * T[i]
            moment += (eta * ca.cross(rv, av) + tau * av) * T[i]
        Mx, My, Mz = moment[0], moment[1], moment[2]
    udot = rotor_force[0] / m - (kt / m) * ua + g * st - (q * w - r * v) + Fd[0] / m - quad[0]
    vdot = rotor_force[1] / m - (kt / m) * va - g * sf * ct - (r * u - pp * w) + Fd[1] / m - quad[1]
    wdot = rotor_force[2] / m - (kt / m) * wa - g * cf * ct - (pp * v - q * u) + Fd[2] / m - quad[2]
    pdot = (Mx - kr * pp - q * r * (jz - jy) + Md[0]) / jx
    qdot = (My - kr * q - pp * r * (jx - jz) + Md[1]) / jy
    rdot = (Mz - kr * r - pp * q * (jy - jx) + Md[2]) / jz
    S = ca.vertcat(
        ca.horzcat(1, sf * st / ct, cf * st / ct),
        ca.horzcat(0, cf, -sf),
        ca.horzcat(0, sf / ct, cf / ct),
    )
    xi_dot = Rm @ V
    sigma_dot = S @ ca.vertcat(pp, q, r)
    f = ca.vertcat(xi_dot, udot, vdot, wdot, sigma_dot, pdot, qdot, rdot)
    # The accelerometer: the same forces without gravity and the Coriolis term.
    a = ca.vertcat(
        rotor_force[0] / m - (kt / m) * ua + Fd[0] / m - quad[0],
        rotor_force[1] / m - (kt / m) * va + Fd[1] / m - quad[1],
        rotor_force[2] / m - (kt / m) * wa + Fd[2] / m - quad[2],
    )
    return x, T, wind, Fd, Md, f, a, p
