"""Periodic impact motions: Newton on the discontinuous impact map.

A P-n orbit with m impacts repeats after n excitation periods (nT) and has m impacts in
that time, at t_1 < ... < t_m < t_1 + nT, the k-th in stroke direction sigma_k (+1 except in
pluck mode). Unknowns: the impact times t_k and the full post-impact physical states
x_k = [q_d, q_d', q_p, q_p', v] (6 m unknowns; the impact positions and velocities are rows
of x_k). With y_k+ = [x_k, s(t_k), c(t_k)] and the exact flow Phi(dt) = expm(M dt),
segment k ends at y_{k+1}- = Phi(t_{k+1} - t_k) y_k+ (t_{m+1} = t_1 + nT, x_{m+1} = x_1),
and the residuals are, for every impact,

    gap:    g(y_{k+1}-) = h y_{k+1}- + delta = 0                        (1 equation)
    reset:  x_{k+1} - [R_{sigma_{k+1}} y_{k+1}-]_x = 0                   (5 equations)

with the analytic Jacobian (the flow commutes with M):

    d y_{k+1}- / d x_k     = Phi[:, :5]
    d y_{k+1}- / d t_k     = -Phi P_x M y_k+      (P_x: keep the physical rows; the start's
                                                   (s, c) moves with t_k)
    d y_{k+1}- / d t_{k+1} = M y_{k+1}-

Newton runs on scaled unknowns (times in units of T/(2 pi), states by their size on the
guess) with a backtracking line search. Periodicity is built in (x_{m+1} = x_1).
"""
import math
from dataclasses import dataclass, field

import numpy as np

from .system import NX, V, CoupledSystem
from .trajectory import EventSimulation


class NoOrbitFound(ValueError):
    """Newton did not converge (the message says near what and why)."""


class InadmissibleOrbit(ValueError):
    """Newton converged to a solution of the impact equations that is not a motion of the
    harvester; ``reason`` starts with 'gap negative', 'grazing', ... (admissibility)."""

    def __init__(self, reason: str, orbit=None, message: str | None = None):
        super().__init__(message or reason)
        self.reason = reason
        self.orbit = orbit


@dataclass
class Guess:
    """Approximate switching points: impact times (s), post-impact states (m x 7 or m x 5)."""

    n: int
    times: np.ndarray
    states: np.ndarray
    directions: np.ndarray


@dataclass
class PeriodicOrbit:
    """A solution of the impact equations and what was computed about it."""

    system: CoupledSystem
    n: int
    times: np.ndarray          #: (m,) impact times, t_1 in [0, nT)
    after: np.ndarray          #: (m, 7) post-impact states y_k+
    before: np.ndarray         #: (m, 7) pre-impact states y_k-
    directions: np.ndarray     #: (m,) stroke direction of each impact
    iterations: int = 0
    residual: float = 0.0
    eigenvalues: np.ndarray | None = None
    monodromy: np.ndarray | None = None
    stability: str = ""
    admissible: bool | None = None
    reason: str = ""
    margins: dict = field(default_factory=dict)
    power: float | None = None

    @property
    def m(self) -> int:
        return len(self.times)

    @property
    def frequency(self) -> float:
        return self.system.frequency

    @property
    def duration(self) -> float:
        """n T (s)."""
        return self.n * self.system.period

    @property
    def intervals(self) -> np.ndarray:
        """Free-flight durations t_{k+1} - t_k (s)."""
        t = np.append(self.times, self.times[0] + self.duration)
        return np.diff(t)

    def unknowns(self) -> np.ndarray:
        return np.concatenate([self.times, self.after[:, :NX].ravel()])

    def switching_points(self) -> list:
        """One dict per impact: t (s), phase (t / T mod n), z (piezo tip, m), tip velocities
        before/after (m/s), voltage (V)."""
        s = self.system
        out = []
        for k in range(self.m):
            b, a = s.tips(self.before[k]), s.tips(self.after[k])
            out.append({"t": float(self.times[k]),
                        "phase": float(self.times[k] / s.period),
                        "z": b["zp"], "vd_before": b["vd"], "vp_before": b["vp"],
                        "vd_after": a["vd"], "vp_after": a["vp"], "voltage": a["v"],
                        "direction": float(self.directions[k])})
        return out

    def state_at(self, t: float) -> np.ndarray:
        """y on the orbit at time t (s); at an impact time the post-impact state."""
        span = self.duration
        shift = math.floor((t - self.times[0]) / span) * span
        local = t - shift
        k = int(np.searchsorted(self.times, local, side="right")) - 1
        k = max(k, 0)
        return self.system.flow(self.after[k], local - self.times[k])

    def peak_voltage(self, samples: int = 400) -> float:
        """Largest |v| (V) along the orbit, sampled ``samples`` times on each free flight."""
        flow = self.system.flow
        return max(float(np.max(np.abs(flow.sample(y, np.linspace(0.0, dt, samples))[:, V])))
                   for y, dt in zip(self.after, self.intervals))

    def describe(self) -> str:
        lines = [f"P-{self.n} orbit with {self.m} impact(s) per {self.n} period(s) at "
                 f"{self.frequency:.6g} Hz"]
        for k, p in enumerate(self.switching_points(), 1):
            lines.append(f"  impact {k}: t = {p['t']:.9g} s (phase {p['phase']:.6f} T), "
                         f"z = {p['z']:.6g} m, vd+ = {p['vd_after']:.6g} m/s, "
                         f"vp+ = {p['vp_after']:.6g} m/s (vd- = {p['vd_before']:.6g}, "
                         f"vp- = {p['vp_before']:.6g}), v = {p['voltage']:.6g} V")
        if self.eigenvalues is not None:
            ev = ", ".join(_fmt_complex(l) for l in self.eigenvalues)
            lines.append(f"  eigenvalues: {ev}")
            lines.append(f"  largest |lambda| = {np.max(np.abs(self.eigenvalues)):.6g}: "
                         f"{self.stability}")
        if self.admissible is not None:
            lines.append("  admissible" if self.admissible else f"  NOT admissible: {self.reason}")
        if self.power is not None:
            lines.append(f"  average power: {self.power:.6g} W, peak voltage "
                         f"{self.peak_voltage():.6g} V")
        return "\n".join(lines)


def _fmt_complex(z) -> str:
    z = complex(z)
    if abs(z.imag) < 1e-14 * max(1.0, abs(z)):
        return f"{z.real:.6g}"
    return f"{z.real:.6g}{z.imag:+.6g}j"


# --- the impact equations --------------------------------------------------------------
def segments(system: CoupledSystem, n: int, times, states):
    """Per segment k: (dt, y_k+, Phi, y_{k+1}-) for impact times and post-impact x_k."""
    m = len(times)
    out = []
    for k in range(m):
        t_end = times[k + 1] if k + 1 < m else times[0] + n * system.period
        dt = t_end - times[k]
        y_plus = system.augment(states[k], times[k])
        phi = system.flow.transition(dt)
        out.append((dt, y_plus, phi, phi @ y_plus))
    return out


def residual(system: CoupledSystem, n: int, directions, unknowns, jacobian: bool = True):
    """Residual (6m,) of the impact equations at ``unknowns`` = [t_1..t_m, x_1..x_m] and, if
    asked, its Jacobian (6m, 6m). Rows per impact j: [gap, reset (5)]."""
    m = len(directions)
    times = np.asarray(unknowns[:m], dtype=float)
    states = np.asarray(unknowns[m:], dtype=float).reshape(m, NX)
    mat, h = system.matrix, system.gap_row
    res = np.zeros(6 * m)
    jac = np.zeros((6 * m, 6 * m)) if jacobian else None
    for k, (dt, y_plus, phi, y_minus) in enumerate(segments(system, n, times, states)):
        j = (k + 1) % m
        reset = system.reset(directions[j]).matrix
        row = 6 * j
        res[row] = h @ y_minus + system.rest_gap
        res[row + 1:row + 6] = states[j] - (reset @ y_minus)[:NX]
        if not jacobian:
            continue
        my = mat @ y_plus
        my[NX:] = 0.0
        d_start = -phi @ my                      # d y- / d t_k
        d_end = mat @ y_minus                    # d y- / d t_{k+1}  (t_1 + nT for k = m-1)
        d_x = phi[:, :NX]                        # d y- / d x_k
        for col, d in ((k, d_start), (j, d_end)):
            jac[row, col] += h @ d
            jac[row + 1:row + 6, col] -= (reset @ d)[:NX]
        cols = slice(m + NX * k, m + NX * (k + 1))
        jac[row, cols] += h @ d_x
        jac[row + 1:row + 6, cols] -= (reset @ d_x)[:NX]
        jac[row + 1:row + 6, m + NX * j:m + NX * (j + 1)] += np.eye(NX)
    return res, jac


def scales(system: CoupledSystem, n: int, states):
    """(unknown scales (6m,), residual scales (6m,)) from the size of the states."""
    states = np.asarray(states, dtype=float)[:, :NX]
    m = len(states)
    mag = np.max(np.abs(states), axis=0)
    wd = system.driving.model.natural_frequency
    wp = system.piezo.model.natural_frequency
    x = np.empty(NX)
    x[1] = mag[1] + 1e-12
    x[0] = max(mag[0], x[1] / wd)
    x[3] = mag[3] + 1e-12
    x[2] = max(mag[2], x[3] / wp)
    # a voltage near zero at the guess's impacts must not weigh the electric rows by 1e12:
    # floor at the open-circuit voltage of a displacement of the bimorph's scale
    el = system.piezo.model.electrical
    x[4] = max(mag[4], abs(el.theta) * x[2] / el.capacitance) + 1e-12
    tscale = system.period / (2.0 * math.pi)
    gscale = system.rest_gap + system.amplitude
    unknown = np.concatenate([np.full(m, tscale), np.tile(x, m)])
    res = np.tile(np.concatenate([[gscale], x]), m)
    return unknown, res


def newton(fun, x0, xscale, fscale, tol=1e-11, max_iter=40):
    """Damped Newton on fun(x) -> (F, J) in scaled variables. Returns (x, iterations, |F|)
    or raises NoOrbitFound."""
    x = np.array(x0, dtype=float)
    f, j = fun(x)
    if j is None or not np.all(np.isfinite(f)):
        raise NoOrbitFound("the guess is not usable (impact times out of order)")
    norm = np.linalg.norm(f / fscale)
    for it in range(1, max_iter + 1):
        js = j * xscale[None, :] / fscale[:, None]
        try:
            step = -np.linalg.solve(js, f / fscale)
        except np.linalg.LinAlgError:
            raise NoOrbitFound("singular Jacobian") from None
        if not np.all(np.isfinite(step)):
            raise NoOrbitFound("singular Jacobian")
        lam = 1.0
        while True:
            xn = x + lam * step * xscale
            fn, jn = fun(xn)
            nn = np.linalg.norm(fn / fscale)
            if np.isfinite(nn) and np.all(np.isfinite(jn)) and \
                    (nn < (1 - 1e-4 * lam) * norm or nn < 1e-13):
                break
            lam *= 0.5
            if lam < 1e-6:
                if norm < 1e-9 and np.max(np.abs(step)) < 1e-6:
                    return x, it, norm          # at the rounding floor: converged
                raise NoOrbitFound(f"line search failed (|F| = {norm:.3g})")
        x, f, j, norm = xn, fn, jn, nn
        if np.max(np.abs(lam * step)) < tol or norm < 1e-13:
            return x, it, norm
    raise NoOrbitFound(f"no convergence in {max_iter} iterations (|F| = {norm:.3g})")


def solve(system: CoupledSystem, guess: Guess, tol=1e-11, max_iter=40) -> PeriodicOrbit:
    """Newton from ``guess``; returns the orbit (stability, admissibility and power are
    filled in by ``analyse``). Raises NoOrbitFound."""
    n, dirs = int(guess.n), np.asarray(guess.directions, dtype=float)
    m = len(dirs)
    times = np.asarray(guess.times, dtype=float)
    states = np.asarray(guess.states, dtype=float)[:, :NX]
    order = np.argsort(times)
    times, states, dirs = times[order], states[order], dirs[order]
    x0 = np.concatenate([times, states.ravel()])
    xs, fs = scales(system, n, states)

    span = n * system.period

    def fun(x):
        t = x[:m]
        if np.any(np.diff(np.append(t, t[0] + span)) <= 0.0):
            return np.full(6 * m, np.inf), None      # impacts out of order: reject
        with np.errstate(all="ignore"):
            return residual(system, n, dirs, x)

    x, iterations, norm = newton(fun, x0, xs, fs, tol, max_iter)
    return _orbit(system, n, dirs, x, iterations, norm)


def _orbit(system, n, dirs, x, iterations=0, norm=0.0) -> PeriodicOrbit:
    m = len(dirs)
    times = np.array(x[:m])
    states = np.array(x[m:]).reshape(m, NX)
    span = n * system.period
    if np.any(np.diff(np.append(times, times[0] + span)) <= 0.0):
        raise NoOrbitFound("impact times out of order (the impacts merged or swapped)")
    shift = math.floor(times[0] / span) * span
    times = times - shift
    after, before = [], []
    for k, (dt, y_plus, phi, y_minus) in enumerate(segments(system, n, times, states)):
        after.append(y_plus)
        before.append(y_minus)
    before = np.roll(np.array(before), 1, axis=0)       # y_k- ends segment k-1
    return PeriodicOrbit(system, n, times, np.array(after), before, dirs, iterations, norm)


def analyse(orbit: PeriodicOrbit, admissibility: bool = True) -> PeriodicOrbit:
    """Fill in eigenvalues, stability, admissibility and average power."""
    from . import admissibility as adm, power, stability
    stability.attach(orbit)
    if admissibility:
        adm.attach(orbit)
    orbit.power = power.average_power(orbit)
    return orbit


# --- initial guesses -------------------------------------------------------------------
def default_impacts(system: CoupledSystem, n: int) -> int:
    """m for a P-n orbit: n impacts (bounce, controlled), 2 n (pluck: up and down)."""
    return 2 * n if system.mode == "pluck" else n


def guess_at(orbit: PeriodicOrbit, frequency: float) -> Guess:
    """A guess at ``frequency`` (Hz) from an orbit found at a nearby one: the same impact
    phases and post-impact states."""
    return Guess(orbit.n, orbit.times * orbit.frequency / frequency, orbit.after,
                 orbit.directions)


def guess_from_impacts(system: CoupledSystem, impacts: list, n: int, m: int) -> Guess:
    """The last m impacts of a run (dicts with t, y_after, direction)."""
    if len(impacts) < m:
        raise NoOrbitFound(f"the simulation had {len(impacts)} impact(s), fewer than {m}")
    last = impacts[-m:]
    return Guess(n, np.array([i["t"] for i in last]),
                 np.array([i["y_after"][:NX] for i in last]),
                 np.array([i.get("direction", 1.0) for i in last]))


def simulate_to_steady(system: CoupledSystem, n: int, m: int, y0=None, t0=0.0,
                       periods: int = 400, chunk: int = 25, tol: float = 1e-9):
    """Event-driven exact run until the last m impacts repeat after nT (relative tol) or
    ``periods`` periods; returns (impacts, converged)."""
    sim = EventSimulation(system)
    if y0 is None:
        y0 = system.from_tips(t0, 0.0, 0.0, 0.0, 0.0, 0.0)
    y, t, impacts, state = np.array(y0, dtype=float), float(t0), [], None
    span = n * system.period
    done = 0
    while done < periods:
        run = sim.run(y, t, t + chunk * system.period, state=state)
        impacts.extend(i for i in run.impacts if not i["stick"])
        y, t, state = run.y_end, run.t_end, run.state
        done += chunk
        if run.status != "ok":
            break
        if len(impacts) >= 2 * m and run.stuck_time == 0.0:
            a, b = impacts[-m:], impacts[-2 * m:-m]
            dt = max(abs(x["t"] - z["t"] - span) for x, z in zip(a, b)) / system.period
            dv = max(np.max(np.abs(x["y_after"][:NX] - z["y_after"][:NX])
                            / (np.abs(x["y_after"][:NX]) + 1e-12)) for x, z in zip(a, b))
            recent = [i for i in impacts if i["t"] > t - span - 1e-12]
            if dt < tol and dv < 1e3 * tol and len(recent) == m:
                return impacts, True
    return impacts, False


def guess_from_simulation(system: CoupledSystem, n: int, m: int | None = None, y0=None,
                          t0=0.0, periods: int = 400) -> Guess:
    m = m or default_impacts(system, n)
    impacts, _ = simulate_to_steady(system, n, m, y0, t0, periods)
    return guess_from_impacts(system, impacts, n, m)


def find_orbit(system: CoupledSystem, n: int = 1, m: int | None = None,
               guess: Guess | None = None, require_admissible: bool = True,
               y0=None, periods: int = 400) -> PeriodicOrbit:
    """A P-n orbit with m impacts near ``guess`` (default: the steady state of an exact
    event-driven run from rest). Raises NoOrbitFound / InadmissibleOrbit (ValueErrors)."""
    m = m or default_impacts(system, n)
    where = f"{system.frequency:.6g} Hz"
    try:
        if guess is None:
            guess = guess_from_simulation(system, n, m, y0=y0, periods=periods)
        orbit = solve(system, guess)
    except NoOrbitFound as error:
        raise NoOrbitFound(f"no periodic orbit found near {where} (P-{n}, {m} impact(s)): "
                           f"{error}") from None
    analyse(orbit)
    if require_admissible and not orbit.admissible:
        raise InadmissibleOrbit(orbit.reason, orbit,
                                f"no admissible periodic orbit found near {where} (P-{n}, "
                                f"{m} impact(s)): Newton converged to a solution that is not "
                                f"a motion: {orbit.reason}")
    return orbit
