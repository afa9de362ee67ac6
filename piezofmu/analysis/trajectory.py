"""Event-driven exact simulation with the analysis flow (``system.CoupledSystem``).

Free flight is the exact flow; events are located on it: a scan with steps of 1/20 of the
fastest free period brackets sign changes of the event function and local minima (refined
with Newton on its exact derivative, so touch-and-return dips are not missed), then a
safeguarded Newton on the exact flow locates the zero to rounding. The contact rules are
those of ``cosim.master``: bounce, controlled (contact only while engaged; engaging while the
tips overlap the wrong way disables contact until the gap opens) and pluck (an armed lower
tip crossing the upper one in its stroke direction exchanges the restitution impulse; the
tips pass; re-armed at the next stroke reversal if on the approach side). Impacts slower than
the stick velocity, or a chatter sequence predicted to accumulate within ``chatter_time``,
end in sticking: the tips move together under the contact force that keeps g'' = 0 and
release when it reaches zero (``CoupledSystem.stuck_flow``).

This is faster than the FMU co-simulation and is used for initial guesses and perturbation
measurements; the FMU co-simulation (``piezofmu.run.simulation``) stays the reference.
"""
import math
from dataclasses import dataclass, field

import numpy as np

from ..cosim.contact import accumulation_time, restitution_impulse
from .system import QD1, QP1, CoupledSystem

CHATTER_TIME = 1e-5       # s, as cosim.master.Settings.chatter_time
_EPS = 4.0 * np.finfo(float).eps


def _refine_root(value, lo, hi):
    """Zero of value(tau) -> (f, f') in [lo, hi], f(lo) > 0 >= f(hi): safeguarded Newton."""
    f, d = value(lo)
    tau = lo - f / d if d < 0.0 else 0.5 * (lo + hi)
    for _ in range(200):
        if not lo < tau < hi:
            tau = 0.5 * (lo + hi)
        f, d = value(tau)
        if f > 0.0:
            lo = tau
        else:
            hi = tau
        if f == 0.0 or hi - lo <= _EPS * max(abs(hi), 1e-300):
            return tau
        step = -f / d if d != 0.0 else math.inf
        if abs(step) <= _EPS * max(abs(tau), 1e-300):
            return tau + step if lo < tau + step < hi else tau
        tau = tau + step
    return tau


def _refine_critical(slope, lo, hi):
    """Minimum of f in [lo, hi]: zero of slope(tau) -> (f', f'') with f'(lo) < 0 < f'(hi)."""
    def neg(tau):
        d, dd = slope(tau)
        return -d, -dd
    return _refine_root(neg, lo, hi)


def first_crossing(flow, y0, duration, row, offset=0.0, scan_step=None, at_contact=False,
                   chunk=4096):
    """First tau in (0, duration] where f = row @ y(tau) + offset reaches 0 from above.

    ``y0`` is y(0) under ``flow``; f(0) > 0 is assumed, or f(0) = 0 (to rounding) with
    f'(0) > 0 when ``at_contact`` (just after an impact: the separation is followed past its
    peak). A zero reached by a touch-and-return between scan samples is found through the
    sampled sign change of f' and a refined minimum. Returns tau or None.
    """
    a = flow.matrix
    rate_row, accel_row = row @ a, row @ a @ a

    def value(tau):
        y = flow(y0, tau)
        return float(row @ y) + offset, float(rate_row @ y)

    def slope(tau):
        y = flow(y0, tau)
        return float(rate_row @ y), float(accel_row @ y)

    h = scan_step
    start = 0.0
    while start < duration:
        n = max(1, min(chunk, int(math.ceil((duration - start) / h))))
        taus = np.minimum(start + h * np.arange(n + 1), duration)
        ys = flow.sample(y0, taus)
        f = ys @ row + offset
        d = ys @ rate_row
        for i in range(n):
            lo, hi = taus[i], taus[i + 1]
            if hi <= lo:
                continue
            if at_contact and lo == 0.0:
                if d[0] <= 0.0:
                    continue        # not separating: the caller handles a closing contact
                if f[i + 1] > 0.0:
                    continue
                if d[i + 1] >= 0.0:
                    continue        # below zero only by rounding
                peak = _refine_root(slope, lo, hi)
                fp, _ = value(peak)
                if fp <= 0.0:
                    continue        # never opened beyond rounding
                return _refine_root(value, peak, hi)
            if f[i] <= 0.0:
                return lo if lo == 0.0 else None
            if f[i + 1] <= 0.0:
                return _refine_root(value, lo, hi)
            if d[i] < 0.0 < d[i + 1]:
                tmin = _refine_critical(slope, lo, hi)
                fmin, _ = value(tmin)
                if fmin <= 0.0:
                    return _refine_root(value, lo, tmin)
        start = taus[-1]
    return None


def interior_minima(flow, y0, duration, row, offset=0.0, scan_step=None):
    """Local minima (tau, f) of f = row @ y + offset strictly inside (0, duration), refined,
    plus the end values; used for admissibility and grazing margins."""
    a = flow.matrix
    rate_row, accel_row = row @ a, row @ a @ a

    def slope(tau):
        y = flow(y0, tau)
        return float(rate_row @ y), float(accel_row @ y)

    n = max(2, int(math.ceil(duration / scan_step)))
    taus = np.linspace(0.0, duration, n + 1)
    ys = flow.sample(y0, taus)
    f = ys @ row + offset
    d = ys @ rate_row
    out = []
    for i in range(n):
        if d[i] < 0.0 < d[i + 1]:
            tm = _refine_critical(slope, taus[i], taus[i + 1])
            out.append((tm, float(row @ flow(y0, tm)) + offset))
    return out, (float(f[0]), float(f[-1]))


@dataclass
class Trajectory:
    """Outcome of ``EventSimulation.run``."""

    impacts: list = field(default_factory=list)   # dicts as simulate.Result.impacts (+ y_after)
    t_end: float = 0.0
    y_end: np.ndarray | None = None
    energy: float = 0.0
    events: dict = field(default_factory=dict)
    status: str = "ok"
    stuck_time: float = 0.0
    state: dict | None = None      #: contact state at t_end, to continue with run(state=)


class EventSimulation:
    """Exact event-driven run of a ``CoupledSystem`` (rules as in ``cosim.master``)."""

    def __init__(self, system: CoupledSystem, chatter_time: float = CHATTER_TIME,
                 max_events: int = 200000):
        self.sys = system
        self.chatter_time = chatter_time
        self.max_events = max_events
        self.scan = min(system.fastest_period, system.period) / 20.0

    def apply(self, y, outcome):
        """y with the tip velocities of ``outcome`` (ImpactOutcome) applied."""
        y = np.array(y, dtype=float)
        y[QD1] += (outcome.vd_after - outcome.vd_before) / self.sys.driving.model.tip_gain
        y[QP1] += (outcome.vp_after - outcome.vp_before) / self.sys.piezo.model.tip_gain
        return y

    def run(self, y0, t0: float, t_end: float, max_impacts: int | None = None,
            state: dict | None = None) -> Trajectory:
        """Run from y0 at t0 to t_end. ``state`` (a previous Trajectory.state) continues a
        run with its contact state (stuck, armed, ...); without it the state is inferred
        from y0 as the master does at its start."""
        s = self.sys
        out = Trajectory(events={"impact": 0, "grazing": 0, "stick": 0, "release": 0,
                                 "engage": 0, "disengage": 0, "wrong_side_engage": 0})
        t, y = float(t0), np.array(y0, dtype=float)
        stuck, wrong_side, contact = False, False, False
        stroke, armed = 1.0, True
        if s.mode == "pluck":
            vd = float(s.vd_row @ y)
            stroke = math.copysign(1.0, vd) if vd != 0.0 else 1.0
            armed = stroke * s.gap(y) > 0.0
        # the engagement state is carried, not re-evaluated at switch times (rounding)
        engaged = s.engaged(t)
        if s.mode == "controlled" and engaged and s.gap(y) < 0.0:
            wrong_side = True
        if state is not None:         # continue a previous run where it stopped
            stuck, wrong_side, contact = state["stuck"], state["wrong_side"], state["contact"]
            stroke, armed, engaged = state["stroke"], state["armed"], state["engaged"]
        fast_impacts = 0
        count = 0
        while t < t_end - 1e-15 * max(1.0, abs(t_end)):
            count += 1
            if count > self.max_events:
                out.status = "too many events"
                break
            window = min(t_end - t, s.period)
            if stuck:
                flow, lam = s.stuck_flow()
                candidates = []
                tau = first_crossing(flow, y, window, lam, 0.0, self.scan)
                if tau is not None:
                    candidates.append((tau, "release"))
                if s.mode == "controlled":
                    sw = self._next_switch(t, window)
                    if sw is not None and not sw[1]:
                        candidates.append((sw[0], "disengage"))
                tau, kind = min(candidates) if candidates else (window, None)
                y, inc = flow.step(y, tau)
                out.energy += inc["energy_harvested"]
                out.stuck_time += tau
                t += tau
                if kind is not None:
                    stuck = False
                    out.events["release"] += 1
                    if kind == "disengage":
                        out.events["disengage"] += 1
                        engaged = False
                    contact = True          # free flight starts from grazing
                continue
            flow = s.flow
            candidates = []
            enabled = armed if s.mode == "pluck" else (engaged and not wrong_side)
            sigma = stroke if s.mode == "pluck" else 1.0
            if enabled:
                g0, r0 = sigma * s.gap(y), sigma * s.gap_rate(y)
                # closing while touching: impact now (not right after an impact or a
                # release, where g = 0 and g' = 0 or > 0 up to rounding)
                if g0 <= 0.0 and r0 < 0.0 and not contact:
                    candidates.append((0.0, "impact"))
                else:
                    tau = first_crossing(flow, y, window, sigma * s.gap_row,
                                         sigma * s.rest_gap, self.scan,
                                         at_contact=contact or g0 <= 0.0)
                    if tau is not None:
                        candidates.append((tau, "impact"))
            if s.mode == "controlled":
                sw = self._next_switch(t, window)
                if sw is not None:
                    candidates.append((sw[0], "engage" if sw[1] else "disengage"))
                if wrong_side:
                    tau = first_crossing(flow, y, window, -s.gap_row, -s.rest_gap, self.scan)
                    if tau is not None:
                        candidates.append((tau, "opens"))
            if s.mode == "pluck" and not armed:
                vd = float(s.vd_row @ y)
                if stroke * vd <= 0.0:
                    candidates.append((0.0, "reversal"))
                else:
                    tau = first_crossing(flow, y, window, stroke * s.vd_row, 0.0, self.scan)
                    if tau is not None:
                        candidates.append((tau, "reversal"))
            tau, kind = min(candidates) if candidates else (window, None)
            if tau > 0.0:
                y, inc = flow.step(y, tau)
                out.energy += inc["energy_harvested"]
                t += tau
                contact = False
            if kind == "impact":
                hit = self._impact(t, y, sigma, out)
                if hit is None:                   # grazing: no impulse
                    contact = True
                    if s.mode != "pluck":
                        # as the master: tips meeting without approach speed move together
                        # (released at once by the contact force if they do not press)
                        stuck = True
                        out.events["stick"] += 1
                    continue
                y, stick, dt_prev = hit
                contact = True
                if s.mode == "pluck":
                    armed = False
                if stick:
                    stuck = True
                    out.events["stick"] += 1
                fast_impacts = fast_impacts + 1 if dt_prev < 1e-7 else 0
                if fast_impacts > 1000:
                    stuck = True            # accumulation not caught by the prediction
                    out.events["stick"] += 1
                if max_impacts is not None and len(out.impacts) >= max_impacts:
                    break
            elif kind == "engage":
                engaged = True
                out.events["engage"] += 1
                if s.gap(y) < 0.0:
                    wrong_side = True
                    out.events["wrong_side_engage"] += 1
            elif kind == "disengage":
                engaged = False
                out.events["disengage"] += 1
                wrong_side = False
            elif kind == "opens":
                wrong_side = False
            elif kind == "reversal":
                stroke = -stroke
                g = s.gap(y)
                if abs(g) <= 1e-12 * s.rest_gap + 1e-18:
                    g = s.gap_rate(y)         # at contact: the side it is moving to
                armed = stroke * g > 0.0
        out.t_end, out.y_end = t, y
        out.state = {"stuck": stuck, "wrong_side": wrong_side, "contact": contact,
                     "stroke": stroke, "armed": armed, "engaged": engaged}
        return out

    # --- helpers -----------------------------------------------------------------------
    def _impact(self, t, y, sigma, out):
        s = self.sys
        vd, vp = float(s.vd_row @ y), float(s.vp_row @ y)
        u = sigma * (vd - vp)
        if u <= 0.0:
            out.events["grazing"] += 1
            return None
        e = s.restitution
        stick = False
        if s.mode != "pluck":
            accel = sigma * float(s.gap_accel_row @ y)
            stick = e * u < s.stick_velocity or \
                accumulation_time(e, u, accel) <= self.chatter_time
        outcome = restitution_impulse(vd, vp, *s.masses, 0.0 if stick else e, sigma)
        y_after = self.apply(y, outcome)
        dt_prev = t - out.impacts[-1]["t"] if out.impacts else math.inf
        out.impacts.append({"t": t, "z": float(s.zp_row @ y), "vd_before": vd, "vp_before": vp,
                            "vd_after": outcome.vd_after, "vp_after": outcome.vp_after,
                            "impulse": outcome.impulse, "direction": sigma,
                            "y_before": np.array(y), "y_after": y_after, "stick": stick})
        out.events["impact"] += 1
        return y_after, stick, dt_prev

    def _next_switch(self, t, window):
        """(time from t, engaged after) of the next engagement switch within window."""
        best = None
        per = self.sys.period
        for a, b in self.sys.engagement_phases():
            for edge, on in ((a, True), (b, False)):
                k = math.floor((t - edge) / per) + 1
                for kk in (k - 1, k, k + 1):
                    ts = edge + kk * per
                    tau = ts - t
                    if tau > 1e-13 * max(1.0, abs(t)) and tau <= window:
                        if best is None or tau < best[0]:
                            best = (tau, on)
        return best

