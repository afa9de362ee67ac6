"""An independent reference for the lumped harvester: scipy's solve_ivp with events.

Written from docs/design.md's equations, not from piezofmu.physics, for the tests and the
benchmarks (``benchmarks/model1_speed.py`` imports it from here):
    m_d zd'' + c_d (zd' - zb') + k_d (zd - zb) = -F,       zb = Q sin(2 pi f t)
    m_p zp'' + c_p zp' + k_p zp + theta v = F,  C_p v' + v / R = theta zp'
with Newton restitution at g = zp - zd + delta = 0. No sticking: valid until chatter.
"""
import math

import numpy as np
from scipy.integrate import solve_ivp


def lumped_parameters(config: dict, models: dict | None = None) -> dict:
    """The reference's parameters from a config: lumped values as given, or (for a piezo
    from geometry) the lumped values of ``piezofmu.run.wiring.build_models``. ValueError for
    a base-excited beam that is not a point mass on a spring (base_correction on)."""
    d, p, ex, c = (config[s] for s in ("driving_beam", "piezo", "excitation", "contact"))
    from piezofmu.run.wiring import build_models
    models = models or build_models(config)
    for key, section in (("driving", d), ("piezo", p)):
        m = models[key].model
        if section["base_excited"] and (m.base_inertia != m.mass_q or m.tip_gain != 1.0):
            # e.g. the Erturk-Inman base correction: other equations than the reference's
            raise ValueError(f"the solve_ivp reference is the point-mass model: the "
                             f"base-excited {key} beam of this config is not one (set "
                             f"base_correction = false for a lumped beam)")
    if p["parameters_from"] == "values" and d["parameters_from"] == "values":
        mp, kp, theta, cp = (p["mass_kg"], p["stiffness_n_per_m"], p["coupling_n_per_v"],
                             p["capacitance_f"])
        md, kd = d["mass_kg"], d["stiffness_n_per_m"]
    else:
        dm, pm = models["driving"].model, models["piezo"].model
        md, kd, mp, kp = dm.mass_q, dm.stiffness_q, pm.mass_q, pm.stiffness_q
        theta, cp = pm.electrical.theta, pm.electrical.capacitance
    ini = config["initial"]
    return dict(md=md, kd=kd, zeta_d=d["damping_ratio"], mp=mp, kp=kp,
                zeta_p=p["damping_ratio"], theta=theta, cp=cp, r=p["resistance_ohm"],
                Q=ex["amplitude_m"], f=ex["frequency_hz"], delta=c["gap_m"],
                e=c["restitution"],
                y0=[ini["driving_z_m"], ini["driving_zdot_m_per_s"], ini["piezo_z_m"],
                    ini["piezo_zdot_m_per_s"], ini["voltage_v"]])


def impact_times(p: dict, stop_time: float, rtol: float = 1e-12, atol: float = 1e-16,
                 method: str = "DOP853", max_impacts: int | None = None,
                 t_eval=None) -> list[tuple]:
    """Impacts (t, vd_before, vp_before) of the bounce harvester with parameters ``p`` (SI,
    keys of ``lumped_parameters``) up to ``stop_time`` or ``max_impacts``. ``t_eval``: an
    output grid (s) the solver also evaluates its solution on, as a run with output rows
    would (benchmarks); the values are not returned."""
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

    t, y, impacts = 0.0, np.array(p.get("y0", [0.0] * 5), float), []
    while t < stop_time and (max_impacts is None or len(impacts) < max_impacts):
        grid = None if t_eval is None else t_eval[(t_eval >= t) & (t_eval <= stop_time)]
        sol = solve_ivp(rhs, (t, stop_time), y, method=method, rtol=rtol, atol=atol,
                        events=gap, t_eval=grid)
        if sol.status != 1:
            break
        t, y = sol.t_events[0][0], sol.y_events[0][0].copy()
        u = y[1] - y[3]
        impacts.append((t, y[1], y[3]))
        j = (1 + e) * u / (1 / md + 1 / mp)
        y[1] -= j / md
        y[3] += j / mp
    return impacts
