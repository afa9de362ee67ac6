"""Check an orbit against the FMU co-simulation (``piezofmu.run.simulation``).

The co-simulation starts at t = 0 with base phase 0, so the orbit's state is taken at
t = nT (the first multiple of nT after t_1; the orbit repeats with nT and the base phase
there is 0) by the exact flow, written into the config's [initial] section, and the FMUs
run for ``periods`` excitation periods. Each recorded impact is matched with the orbit
impact nearest in phase (t mod nT); the deviations of the impact times (in periods) and
of the after-impact velocities (relative to the largest tip speed of the orbit) are
reported.
"""
import copy
import math

import numpy as np


def start_state(orbit, perturbation: float = 0.0, rng_seed: int = 0):
    """(t = nT, y there), optionally with the tip velocities perturbed by the relative
    ``perturbation``."""
    t = orbit.duration
    y = np.array(orbit.state_at(t))
    if perturbation:
        y[1] *= 1.0 + perturbation
        y[3] *= 1.0 - 0.5 * perturbation
        y[4] *= 1.0 + 0.3 * perturbation
    return t, y


def cosim_config(orbit, periods: int, perturbation: float = 0.0) -> dict:
    s = orbit.system
    config = copy.deepcopy(s.config)
    _, y = start_state(orbit, perturbation)
    config["initial"] = s.initial_values(0.0, y)
    stop = periods * s.period
    sim = config["simulation"]
    sim["stop_time_s"] = stop
    sim["output_interval_s"] = min(sim["output_interval_s"], s.period / 10.0)
    return config


def pluck_start_warning(orbit) -> str:
    """The master infers the pluck arming at start from the stroke and the gap
    (armed = stroke * g > 0). Returns a warning when that differs from the orbit's own
    arming state at t = nT (the co-simulation then follows a different motion)."""
    from .trajectory import first_crossing
    s = orbit.system
    t_start, y = start_state(orbit)
    vd = float(s.vd_row @ y)
    stroke_m = math.copysign(1.0, vd) if vd else 1.0
    armed_m = stroke_m * s.gap(y) > 0.0
    # the orbit's state: replay the rule from the last impact before nT
    times = orbit.times
    k = int(np.searchsorted(times, t_start - orbit.duration * math.floor(
        t_start / orbit.duration), side="right")) - 1
    k = k % orbit.m
    tk = times[k] + orbit.duration * math.floor((t_start - times[k]) / orbit.duration)
    yk, left = orbit.after[k], t_start - tk
    stroke, armed, tau, first = orbit.directions[k], False, 0.0, True
    scan = min(s.fastest_period, s.period) / 20.0
    while not armed and tau < left:
        yy = s.flow(yk, tau)
        if first and stroke * float(s.vd_row @ yy) <= 0.0:
            step = 0.0
        else:
            step = first_crossing(s.flow, yy, left - tau, stroke * s.vd_row, 0.0, scan,
                                  at_contact=not first)
        if step is None:
            break
        tau += step
        stroke, first = -stroke, False
        armed = stroke * s.gap(s.flow(yk, tau)) > 0.0
    if armed != armed_m or (armed and stroke != stroke_m):
        return (f"pluck arming at t = 0: the co-simulation infers "
                f"{'armed' if armed_m else 'disarmed'} (stroke {stroke_m:+g}), the orbit is "
                f"{'armed' if armed else 'disarmed'} (stroke {stroke:+g}); the runs may differ")
    return ""


def compare(orbit, impacts: list, skip: int = 0) -> dict:
    """Largest deviations of recorded impacts (dicts t, vd_after, vp_after) from the orbit."""
    span = orbit.duration
    per = orbit.system.period
    ref = orbit.switching_points()
    vscale = max(max(abs(p[k]) for k in ("vd_after", "vp_after", "vd_before", "vp_before"))
                 for p in ref)
    dt_max = dv_max = 0.0
    for imp in impacts[skip:]:
        phase = imp["t"] % span
        best = None
        for p in ref:
            d = (phase - p["t"] % span + 0.5 * span) % span - 0.5 * span
            if best is None or abs(d) < abs(best[0]):
                best = (d, p)
        d, p = best
        dt_max = max(dt_max, abs(d) / per)
        dv_max = max(dv_max, abs(imp["vd_after"] - p["vd_after"]) / vscale,
                     abs(imp["vp_after"] - p["vp_after"]) / vscale)
    return {"impacts": len(impacts) - skip, "time_deviation_periods": dt_max,
            "velocity_deviation_relative": dv_max}


def cosimulate(orbit, periods: int = 20, fmu_dir=None, perturbation: float = 0.0,
               last_periods: int | None = None) -> dict:
    """Run the FMUs from the orbit (perturbed if asked) and compare their impacts with it.

    Returns {'impacts', 'expected_impacts', 'time_deviation_periods',
    'velocity_deviation_relative', 'last': (the same over the last ``last_periods``),
    'result': simulate.Result}.
    """
    from ..run.simulation import simulate
    config = cosim_config(orbit, periods, perturbation)
    result = simulate(config, fmu_dir=fmu_dir, label="verify")
    report = compare(orbit, result.impacts)
    report["expected_impacts"] = orbit.m * periods // orbit.n
    if last_periods:
        t0 = (periods - last_periods) * orbit.system.period
        tail = [i for i in result.impacts if i["t"] >= t0 - 1e-12]
        report["last"] = compare(orbit, tail)
        report["last"]["expected_impacts"] = orbit.m * last_periods // orbit.n
    report["error"] = result.error
    report["warning"] = pluck_start_warning(orbit) if orbit.system.mode == "pluck" else ""
    report["result"] = result
    return report
