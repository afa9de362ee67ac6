"""Pseudo-arclength continuation of periodic impact orbits in the excitation frequency.

Unknowns u = [phi_1..phi_m, x_1/X..x_m/X, f/f_0]: impact phases phi_k = Omega t_k (rad),
post-impact states scaled by their size X on the first orbit, and the relative frequency.
G(u) is the residual of ``orbits.residual`` (scaled); dG/dphi and dG/dx are analytic,
dG/df is a central difference over two rebuilt systems (the physics is rebuilt from the
config at each frequency, nothing is re-typed). Predictor u + ds t (t: unit tangent, the
null vector of [G_u]), corrector Newton on [G(u); t.(u - u_pred)] = 0, so folds in f are
passed. Step size adapts to the corrector's iteration count.

Along the branch the test functions of ``stability.test_functions`` (prod(l - 1) for SN,
prod(l + 1) for PD, prod over pairs (l_i l_j - 1) for NS) and the admissibility margins
(smallest gap on the enabled stretches, smallest approach speed; engagement margin in
controlled mode) are monitored; a sign change between two points is located by the
Illinois (secant/bisection) method on the arclength from the earlier point. NS is only
reported when the located point has a complex pair of modulus 1 (else it is a neutral
saddle). A branch ends at a grazing point (the orbit stops being a motion beyond it), at
the end of the frequency range, or when the corrector fails at the smallest step.

``switch_period_doubling`` starts the P-2n branch (2m impacts) at a PD point: the P-n orbit
traversed twice, perturbed by +-eps along the -1 eigenvector at the first impact, solved by
Newton just beyond the PD point (on either side) and kept when its two halves differ.
"""
import math
from dataclasses import dataclass, field

import numpy as np

from . import orbits, stability
from .orbits import Guess, NoOrbitFound, PeriodicOrbit
from .system import NX, CoupledSystem

LABELS = {"SN": "SN", "PD": "PD", "NS": "NS", "gap": "grazing", "speed": "grazing",
          "engage": "engagement boundary"}


@dataclass
class BranchPoint:
    orbit: PeriodicOrbit
    label: str = ""                 #: '', 'SN', 'PD', 'NS', 'grazing', 'start', 'end', ...
    tests: dict = field(default_factory=dict)

    @property
    def frequency(self) -> float:
        return self.orbit.frequency


@dataclass
class Branch:
    n: int
    m: int
    points: list = field(default_factory=list)
    end_reason: str = ""
    name: str = ""

    def special(self):
        return [p for p in self.points if p.label and p.label not in ("start", "end")]


class _Systems:
    """CoupledSystem per frequency (small cache: correctors revisit frequencies)."""

    def __init__(self, config):
        self.config = config
        self.cache = {}

    def __call__(self, f: float) -> CoupledSystem:
        key = float(f)
        hit = self.cache.get(key)
        if hit is None:
            if len(self.cache) > 64:
                self.cache.pop(next(iter(self.cache)))
            hit = self.cache[key] = CoupledSystem(self.config, key)
        return hit


class Continuation:
    """Pseudo-arclength continuation of one branch through ``orbit`` (see module doc)."""

    def __init__(self, config, orbit: PeriodicOrbit, ds: float = 0.02, ds_min: float = 1e-7,
                 ds_max: float = 0.05, rel_df: float = 1e-6, tol: float = 1e-10):
        self.systems = _Systems(config)
        self.n, self.dirs = orbit.n, np.array(orbit.directions)
        self.m = len(self.dirs)
        self.f0 = orbit.frequency
        # scale the states by their range along the whole orbit (not their values at the
        # impacts, which may be near zero and vary fast with f)
        sampled = np.vstack([orbit.system.flow.sample(y, np.linspace(0.0, dt, 64))
                             for y, dt in zip(orbit.after, orbit.intervals)])
        xs, fs = orbits.scales(orbit.system, self.n, sampled)
        self.xscale = np.tile(xs[-NX:], self.m)
        self.fscale = np.concatenate([fs[:6]] * self.m)
        self.ds, self.ds_min, self.ds_max = ds, ds_min, ds_max
        self.rel_df, self.tol = rel_df, tol

    # --- variables ---------------------------------------------------------------------
    def pack(self, orbit: PeriodicOrbit) -> np.ndarray:
        w = 2.0 * math.pi * orbit.frequency
        return np.concatenate([orbit.times * w, orbit.after[:, :NX].ravel() / self.xscale,
                               [orbit.frequency / self.f0]])

    def unpack(self, u):
        f = u[-1] * self.f0
        w = 2.0 * math.pi * f
        return f, np.concatenate([u[:self.m] / w, u[self.m:-1] * self.xscale])

    def G(self, u, jacobian=True, f_column=None):
        """Scaled residual and Jacobian in u; ``f_column`` reuses a d/df column (chord)."""
        f, x = self.unpack(u)
        system = self.systems(f)
        with np.errstate(all="ignore"):
            res, jac = orbits.residual(system, self.n, self.dirs, x, jacobian)
        res = res / self.fscale
        if not jacobian:
            return res, None
        w = 2.0 * math.pi * f
        ju = np.empty((len(res), len(u)))
        ju[:, :self.m] = jac[:, :self.m] / w / self.fscale[:, None]
        ju[:, self.m:-1] = jac[:, self.m:] * self.xscale[None, :] / self.fscale[:, None]
        if f_column is not None:
            ju[:, -1] = f_column
            return res, ju
        h = self.rel_df
        up, um = np.array(u), np.array(u)
        up[-1] += h
        um[-1] -= h
        ju[:, -1] = (self.G(up, False)[0] - self.G(um, False)[0]) / (2.0 * h)
        return res, ju

    def tangent(self, ju, orientation=None) -> np.ndarray:
        """Unit null vector of G_u, oriented so that det([G_u; t]) has the sign
        ``orientation`` (constant along a branch between branch points)."""
        _, _, vt = np.linalg.svd(ju)
        t = vt[-1] / np.linalg.norm(vt[-1])
        if orientation is not None and np.sign(np.linalg.det(np.vstack([ju, t]))) != orientation:
            t = -t
        return t

    @staticmethod
    def orientation(ju, t) -> float:
        return float(np.sign(np.linalg.det(np.vstack([ju, t]))))

    def correct(self, u_pred, t, max_iter=10):
        """Newton on [G; t.(u - u_pred)] = 0; returns (u, Jacobian of G, iterations)."""
        u = np.array(u_pred)
        limit = 0.5                # a corrector step this large has lost the branch
        column = None
        try:
            for it in range(1, max_iter + 1):
                # d/df from the predictor on (a chord in that one column); exact at the end
                g, ju = self.G(u, f_column=column)
                column = ju[:, -1]
                a = np.vstack([ju, t])
                rhs = np.concatenate([g, [t @ (u - u_pred)]])
                du = -np.linalg.solve(a, rhs)
                if not np.all(np.isfinite(du)) or np.max(np.abs(du)) > limit:
                    return None
                u = u + du
                if u[-1] <= 0.0:
                    return None
                if np.max(np.abs(du)) < self.tol:
                    g, ju = self.G(u)
                    if np.max(np.abs(g)) < 1e-8:
                        return u, ju, it
        except (np.linalg.LinAlgError, ValueError):
            return None            # singular, or a frequency the physics rejects
        return None

    def orbit_at(self, u) -> PeriodicOrbit:
        f, x = self.unpack(u)
        system = self.systems(f)
        orbit = orbits.analyse(orbits._orbit(system, self.n, self.dirs, x))
        if orbit.stability == stability.GRAZING:
            # no multipliers, no monitors: the branch cannot be followed through here
            raise NoOrbitFound("an impact at zero approach speed (grazing)")
        return orbit

    # --- monitoring --------------------------------------------------------------------
    @staticmethod
    def monitors(orbit: PeriodicOrbit) -> dict:
        tests = stability.test_functions(orbit.eigenvalues)
        tests.update(orbit.margins)
        return tests

    def locate(self, u_a, t_a, ds_b, key, value_a, value_b, tol=1e-13):
        """Zero of monitor ``key`` on the arc from u_a (sigma = 0) to sigma = ds_b."""
        lo, hi, flo, fhi = 0.0, ds_b, value_a, value_b
        best = None
        side = 0
        for _ in range(80):
            sigma = (lo * fhi - hi * flo) / (fhi - flo) if fhi != flo else 0.5 * (lo + hi)
            if not (min(lo, hi) < sigma < max(lo, hi)):
                sigma = 0.5 * (lo + hi)
            hit = self.correct(u_a + sigma * t_a, t_a)
            if hit is None:
                sigma = 0.5 * (lo + hi)
                hit = self.correct(u_a + sigma * t_a, t_a)
                if hit is None:
                    return best
            u, ju, _ = hit
            try:
                orbit = self.orbit_at(u)
            except NoOrbitFound:
                return best
            value = self.monitors(orbit)[key]
            best = (u, ju, orbit)
            if value == 0.0 or abs(hi - lo) < tol * max(abs(ds_b), 1e-300):
                return best
            if (value > 0) == (flo > 0):
                lo, flo = sigma, value
                if side == -1:
                    fhi *= 0.5
                side = -1
            else:
                hi, fhi = sigma, value
                if side == 1:
                    flo *= 0.5
                side = 1
        return best

    # --- the branch --------------------------------------------------------------------
    def run(self, orbit: PeriodicOrbit, f_stop: float, max_points: int = 400,
            name: str = "", stop_at_grazing: bool = True, f_range=None, direction=None,
            stop=None, on_point=None) -> Branch:
        """Continue from ``orbit`` towards ``f_stop`` (Hz).

        ``f_range`` (lo, hi): the branch also ends where it leaves this range (default:
        between the start and f_stop). ``direction``: a vector in u whose dot product with
        the initial tangent must be positive (default: towards f_stop). ``stop(orbit)``
        returns a reason to end the branch at an orbit, or ''. ``on_point(orbit)`` is
        called for every regular point (progress reporting).
        """
        branch = Branch(self.n, self.m, name=name)
        lo, hi = f_range if f_range is not None else sorted((orbit.frequency, f_stop))
        lo, hi = lo / self.f0, hi / self.f0
        u = self.pack(orbit)
        g, ju = self.G(u)
        t = self.tangent(ju)
        if direction is not None:
            if t @ direction < 0.0:
                t = -t
        elif (t[-1] > 0) != (f_stop / self.f0 > u[-1]):
            t = -t
        sign = self.orientation(ju, t)
        point = BranchPoint(orbit, "start", self.monitors(orbit))
        branch.points.append(point)
        ds = self.ds
        while len(branch.points) < max_points:
            hit = self.correct(u + ds * t, t)
            if hit is None:
                ds *= 0.5
                if ds < self.ds_min:
                    branch.end_reason = "corrector failed at the smallest step"
                    break
                continue
            u_new, ju_new, iterations = hit
            t_new = self.tangent(ju_new, sign)
            if t_new @ t < 0.5:
                # the tangent turned by more than 60 degrees (det-oriented: a branch point,
                # or a step too long for the curvature): shorten, or keep the direction
                if ds > 4 * self.ds_min:
                    ds *= 0.25
                    continue
                if t_new @ t < 0.0:
                    sign, t_new = -sign, -t_new
            try:
                new_orbit = self.orbit_at(u_new)
            except NoOrbitFound as error:
                ds *= 0.5
                if ds < self.ds_min:
                    branch.end_reason = str(error)
                    break
                continue
            edge = hi if u_new[-1] > hi else (lo if u_new[-1] < lo else None)
            tests = self.monitors(new_orbit)
            events = []
            for key in tests:
                a, b = point.tests.get(key), tests[key]
                if a is None or math.isinf(a) or math.isinf(b):
                    continue
                if (a > 0) != (b > 0):
                    events.append(key)
            located = []
            for key in events:
                found = self.locate(u, t, ds, key, point.tests[key], tests[key])
                if found is None:
                    continue
                uu, _, oo = found
                if not _confirmed(key, oo.eigenvalues):
                    continue          # e.g. a multiplier through infinity at grazing
                located.append((float(t @ (uu - u)), LABELS[key], oo, key))
            located.sort(key=lambda item: item[0])
            ended = False
            for _, label, oo, key in located:
                if not lo <= oo.frequency / self.f0 <= hi:
                    continue
                branch.points.append(BranchPoint(oo, label, self.monitors(oo)))
                if key in ("gap", "speed", "engage") and stop_at_grazing and \
                        tests[key] <= 0.0 < point.tests[key]:
                    branch.end_reason = f"{label} at {oo.frequency:.8g} Hz"
                    ended = True
                    break
            if ended:
                break
            if edge is not None:
                last = self._land(u, t, u_new, edge)
                if last is not None:
                    branch.points.append(BranchPoint(last, "end", self.monitors(last)))
                branch.end_reason = "end of the frequency range"
                break
            point = BranchPoint(new_orbit, "", tests)
            branch.points.append(point)
            if on_point is not None:
                on_point(new_orbit)
            reason = stop(new_orbit) if stop else ""
            if reason:
                point.label = "end"
                branch.end_reason = reason
                break
            t = t_new
            u = u_new
            ds = min(ds * 1.5, self.ds_max) if iterations <= 3 else \
                (ds * 0.7 if iterations >= 6 else ds)
        else:
            branch.end_reason = f"{max_points} points"
        return branch

    def _land(self, u_a, t_a, u_b, target):
        """The orbit at f = target between u_a and u_b (fixed-frequency Newton)."""
        frac = (target - u_a[-1]) / (u_b[-1] - u_a[-1])
        u = u_a + frac * (u_b - u_a)
        f, x = self.unpack(u)
        system = self.systems(target * self.f0)
        m = self.m
        guess = Guess(self.n, x[:m] * f / (target * self.f0), x[m:].reshape(m, NX), self.dirs)
        try:
            return orbits.analyse(orbits.solve(system, guess))
        except NoOrbitFound:
            return None


def _confirmed(key, values, tol=1e-3) -> bool:
    """Does a located zero of test function ``key`` have the multiplier it stands for?"""
    values = np.asarray(values)
    if key == "SN":
        return bool(np.any(np.abs(values - 1.0) < tol))
    if key == "PD":
        return bool(np.any(np.abs(values + 1.0) < tol))
    if key == "NS":
        pair = values[np.abs(values.imag) > 1e-8]
        return bool(np.any(np.abs(np.abs(pair) - 1.0) < tol))
    return True


def continue_orbit(config, orbit: PeriodicOrbit, f_stop: float, max_points: int = 400,
                   **options) -> Branch:
    return Continuation(config, orbit, **options).run(orbit, f_stop, max_points)


# --- branch switching ------------------------------------------------------------------
def doubled(orbit: PeriodicOrbit) -> Guess:
    """The orbit traversed twice as a P-2n guess with 2m impacts."""
    span = orbit.duration
    return Guess(2 * orbit.n, np.concatenate([orbit.times, orbit.times + span]),
                 np.vstack([orbit.after[:, :NX], orbit.after[:, :NX]]),
                 np.concatenate([orbit.directions, orbit.directions]))


def halves_distance(orbit: PeriodicOrbit) -> float:
    """Relative distance between the two halves of a P-2n orbit (0: a doubled P-n)."""
    m = orbit.m // 2
    a, b = orbit.after[:m, :NX], orbit.after[m:, :NX]
    scale = np.max(np.abs(orbit.after[:, :NX]), axis=0) + 1e-300
    dt = np.abs(orbit.times[m:] - orbit.times[:m] - orbit.duration / 2) / orbit.system.period
    return float(max(np.max(np.abs(a - b) / scale), np.max(dt)))


def switch_period_doubling(config, pd_orbit: PeriodicOrbit,
                           amplitudes=(1e-2, 3e-2, 3e-3, 1e-1)):
    """(P-2n orbit born at the PD point ``pd_orbit``, Continuation set up for it, direction
    away from the PD in its u) or None.

    The doubled P-n orbit solves the P-2n equations for every f; the P-2n branch through
    the PD point is picked out by fixing its antisymmetric part: with d = (+w at impact 1,
    -w at impact m+1) in the scaled unknowns (w: eigenvector of the multiplier -1), solve
    G(u) = 0 and d.(u - u_pd) = a |d|^2 for (u, f) by Newton from u_pd + a d. Doubled P-n
    orbits have d.(u - u_pd) = 0, so a != 0 excludes them (Lyapunov-Schmidt).
    """
    w = stability.eigenvector(pd_orbit, -1.0)
    base = doubled(pd_orbit)
    system = pd_orbit.system
    seed = orbits._orbit(system, base.n, base.directions,
                         np.concatenate([base.times, base.states.ravel()]))
    cont = Continuation(config, seed)
    u0 = cont.pack(seed)
    m = pd_orbit.m
    d = np.zeros_like(u0)
    ws = np.tile(w, 1) / cont.xscale[:NX]
    ws /= np.max(np.abs(ws))
    d[2 * m:2 * m + NX] = ws
    d[2 * m + NX * m:2 * m + NX * (m + 1)] = -ws
    for amp in amplitudes:
        for sign in (1.0, -1.0):
            a = sign * amp
            u = u0 + a * d
            try:
                for _ in range(30):
                    g, ju = cont.G(u)
                    rhs = np.concatenate([g, [d @ (u - u0) - a * (d @ d)]])
                    du = -np.linalg.solve(np.vstack([ju, d]), rhs)
                    if not np.all(np.isfinite(du)) or np.max(np.abs(du)) > 0.5:
                        raise NoOrbitFound("diverged")
                    u = u + du
                    if np.max(np.abs(du)) < 1e-11:
                        break
                else:
                    raise NoOrbitFound("no convergence")
                orbit = cont.orbit_at(u)
            except (NoOrbitFound, np.linalg.LinAlgError, ValueError):
                continue
            if halves_distance(orbit) > 1e-6 and orbit.admissible:
                return orbit, cont, sign * d
    return None
