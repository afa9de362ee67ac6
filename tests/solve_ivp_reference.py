"""An independent reference for the lumped harvester: scipy's solve_ivp with events.

Written from DESIGN.md's equations, not from piezofmu.physics, for benchmarks:
    m_d zd'' + c_d (zd' - zb') + k_d (zd - zb) = -F,       zb = Q sin(2 pi f t)
    m_p zp'' + c_p zp' + k_p zp + theta v = F,  C_p v' + v / R = theta zp'
with Newton restitution at g = zp - zd + delta = 0. No sticking: valid until chatter.
"""
import math

import numpy as np
from scipy.integrate import solve_ivp


def impact_times(p: dict, stop_time: float, rtol: float = 1e-12, atol: float = 1e-15,
                 method: str = "DOP853") -> list[float]:
    """Impact times (s) of the bounce harvester with parameters ``p`` (SI, see keys)."""
    md, kd, zeta_d = p["md"], p["kd"], p["zeta_d"]
    mp, kp, zeta_p = p["mp"], p["kp"], p["zeta_p"]
    theta, cp, r = p["theta"], p["cp"], p["r"]
    q, w, delta, e = p["Q"], 2 * math.pi * p["f"], p["delta"], p["e"]
    cd, cpd = 2 * zeta_d * math.sqrt(kd * md), 2 * zeta_p * math.sqrt(kp * mp)

    def rhs(t, y):
        zd, vd, zp, vp, v = y
        zb, vb = q * math.sin(w * t), q * w * math.cos(w * t)
        return [vd, (-cd * (vd - vb) - kd * (zd - zb)) / md,
                vp, (-cpd * vp - kp * zp - theta * v) / mp,
                (theta * vp - v / r) / cp]

    def gap(t, y):
        return y[2] - y[0] + delta
    gap.terminal, gap.direction = True, -1

    t, y, times = 0.0, np.array(p.get("y0", [0.0] * 5), float), []
    while t < stop_time:
        sol = solve_ivp(rhs, (t, stop_time), y, method=method, rtol=rtol, atol=atol,
                        events=gap)
        if sol.status != 1:
            break
        t, y = sol.t_events[0][0], sol.y_events[0][0].copy()
        u = y[1] - y[3]
        j = (1 + e) * u / (1 / md + 1 / mp)
        y[1] -= j / md
        y[3] += j / mp
        times.append(t)
        # restart just past the surface: solve_ivp would re-detect the event at once
        sol = solve_ivp(rhs, (t, t + 1e-9), y, method=method, rtol=rtol, atol=atol)
        t, y = sol.t[-1], sol.y[:, -1]
    return times
