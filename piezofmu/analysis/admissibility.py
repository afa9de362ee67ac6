"""Is a solution of the impact equations a motion of the harvester?

Checked on the exact flow of every segment (sampled at 1/20 of the fastest free period, local
minima refined with Newton on g' = 0), with the rules of ``cosim.master``:

* every impact has a positive approach speed u = sigma (zd_d - zd_p) > 0 (else 'grazing');
* bounce: g > 0 strictly between impacts (else 'gap negative'; a minimum at 0 within
  ``GRAZE_TOL`` is 'grazing');
* controlled: every impact happens while engaged, and g > 0 on every engaged stretch
  between impacts where contact is enabled (a crossing while engaged is a violation;
  engaging with the tips on the wrong side, g < 0, disables contact until the gap opens,
  as in the master);
* pluck (crossing rule): after impact k the contact is disarmed; at each reversal of the
  lower tip's stroke it re-arms if the tip is on the approach side (stroke * g > 0); once
  armed with stroke sigma, sigma g > 0 until impact k+1, which must have direction sigma.
* restitution with e u below the stick velocity would end in sticking.

``margins`` (signed, positive when admissible) feed the grazing detection of continuation:
'gap' (smallest g on the stretches where contact is enabled, excluding the impacts
themselves), 'speed' (smallest approach speed), 'engage' (controlled: smallest time from an
impact to an engagement switch), and in pluck mode the arming gaps are part of 'gap'.
"""
import math

import numpy as np

from .trajectory import first_crossing, interior_minima

GRAZE_TOL = 1e-12     # m: a gap minimum this close to 0 counts as grazing


def _segment_minimum(system, y0, duration, sign, start=0.0, end=None, scan=None,
                     include_start=True):
    """Smallest value of sign * g over [start, end] of a segment (interior minima and the
    ends that are not impacts; the start also not when ``include_start`` is False)."""
    flow = system.flow
    end = duration if end is None else end
    ya = flow(y0, start)
    mins, (fa, fb) = interior_minima(flow, ya, end - start, sign * system.gap_row,
                                     sign * system.rest_gap, scan)
    values = [(start + t, f) for t, f in mins]
    if start > 0.0 and include_start:
        values.append((start, fa))
    if end < duration:
        values.append((end, fb))
    if not values:
        return math.inf, None
    t, f = min(values, key=lambda p: p[1])
    return f, t


def check(orbit):
    """(admissible, reason, margins) of a PeriodicOrbit."""
    s = orbit.system
    scan = min(s.fastest_period, s.period) / 20.0
    m = orbit.m
    margins = {"gap": math.inf, "speed": math.inf}
    if s.mode == "controlled":
        margins["engage"] = math.inf
    reasons = []
    intervals = orbit.intervals
    for j in range(m):
        tips = s.tips(orbit.before[j])
        u = orbit.directions[j] * (tips["vd"] - tips["vp"])
        margins["speed"] = min(margins["speed"], u)
        if u <= 0.0:
            reasons.append(f"grazing: approach speed {u:.3g} m/s <= 0 at impact {j + 1} "
                           f"(t = {orbit.times[j]:.9g} s)")
        elif s.restitution * u < s.stick_velocity:
            reasons.append(f"sticking: rebound speed {s.restitution * u:.3g} m/s below the "
                           f"stick velocity at impact {j + 1}")
        if s.mode == "controlled":
            margin = s.engagement_margin(orbit.times[j])
            margins["engage"] = min(margins["engage"], margin)
            if margin <= 0.0:
                reasons.append(f"impact {j + 1} while disengaged (t = {orbit.times[j]:.9g} s)")
    for k in range(m):
        y0, dt, t0 = orbit.after[k], intervals[k], orbit.times[k]
        j = (k + 1) % m
        if s.mode == "bounce":
            value, where = _segment_minimum(s, y0, dt, 1.0, scan=scan)
            stretch = "between impacts"
        elif s.mode == "controlled":
            value, where = _controlled_segment(s, y0, t0, dt, scan)
            stretch = "while engaged"
        else:
            value, where, problem = _pluck_segment(s, orbit, k, scan)
            stretch = "while armed"
            if problem:
                reasons.append(problem)
        margins["gap"] = min(margins["gap"], value)
        if value < -GRAZE_TOL:
            reasons.append(f"gap negative {stretch}: g = {value:.3g} m at "
                           f"t = {t0 + where:.9g} s (segment {k + 1})")
        elif value <= GRAZE_TOL:
            reasons.append(f"grazing: the gap touches zero {stretch} at "
                           f"t = {t0 + where:.9g} s (segment {k + 1})")
    return not reasons, "; ".join(reasons), margins


def _controlled_segment(s, y0, t0, dt, scan):
    """Smallest gap on the stretches of a segment where contact is enabled: engaged, except
    that engaging while the tips overlap the wrong way (g < 0) disables contact until the
    gap opens (the master's wrong-side rule)."""
    value, where = math.inf, None
    for a, b in s.engaged_intervals(t0, t0 + dt):
        start, end, include = a - t0, b - t0, True
        if start > 0.0 and s.gap(s.flow(y0, start)) < 0.0:
            ya = s.flow(y0, start)
            opens = first_crossing(s.flow, ya, end - start, -s.gap_row, -s.rest_gap, scan)
            if opens is None:
                continue                  # stays on the wrong side while engaged
            start, include = start + opens, False
        v, w = _segment_minimum(s, y0, dt, 1.0, start, end, scan, include)
        if v < value:
            value, where = v, w
    return value, where


def _pluck_segment(s, orbit, k, scan):
    """Pluck crossing rule on segment k: (margin, where, problem or '')."""
    flow = s.flow
    y0, dt = orbit.after[k], orbit.intervals[k]
    j = (k + 1) % orbit.m
    stroke = orbit.directions[k]
    tau, margin, where = 0.0, math.inf, 0.0
    armed_at = None
    y = np.array(y0)
    first = True
    while tau < dt:
        if first and stroke * float(s.vd_row @ y) <= 0.0:
            step = 0.0                    # the impulse reversed the lower tip at once
        else:
            step = first_crossing(flow, y, dt - tau, stroke * s.vd_row, 0.0, scan,
                                  at_contact=not first)
        if step is None:
            break
        tau += step
        y = flow(y0, tau)
        stroke, first = -stroke, False
        g = s.gap(y)
        if abs(g) <= 1e-12 * s.rest_gap + 1e-18:
            g = s.gap_rate(y)             # at contact: the side it is moving to
        if stroke * g > 0.0:
            armed_at = tau
            if tau > 0.0 and stroke * s.gap(y) < margin:
                margin, where = stroke * s.gap(y), tau
            break
        if tau > 0.0 and -stroke * s.gap(y) < margin:   # correctly not armed: a margin
            margin, where = -stroke * s.gap(y), tau
    if armed_at is None:
        return margin, where, (f"impact {j + 1} while disarmed (no stroke reversal re-arms "
                               f"the contact after impact {k + 1})")
    if stroke != orbit.directions[j]:
        return margin, where, (f"impact {j + 1} in direction {orbit.directions[j]:+g} but "
                               f"the contact re-armed for {stroke:+g}")
    if armed_at < dt:
        v, w = _segment_minimum(s, y0, dt, stroke, armed_at, dt, scan)
        if v < margin:
            margin, where = v, w
    return margin, where, ""


def attach(orbit):
    orbit.admissible, orbit.reason, orbit.margins = check(orbit)
    return orbit
