"""The coupled linear flow of both beams between impacts, and the impact reset, as maps over
one combined augmented state

    y = [q_d, q_d', q_p, q_p', v, s, c],   s = Q sin(Omega t), c = Q cos(Omega t).

Nothing here re-types an equation of motion: the matrix M of y' = M y is assembled from the
two ``BeamSubsystem.state_matrix()`` blocks (block diagonal in the beam states, sharing one
(s, c) generator; the held tip force F is zero between impacts), the tip rows from
``tip_position_row``/``tip_velocity_row``, the harvested-energy integrand from
``quadratic_forms()``, the exact flow from ``ExactLTI``, and the reset from
``cosim.contact.restitution_impulse`` (it is linear in the two velocities, so its matrix is
read off by applying it to unit velocities).

Gap (see ``cosim.master.Master.gap``): g = z_p - z_d + delta, delta = contact.gap_m; an impact
in stroke direction sigma (+1 up, -1 down; pluck mode only uses -1) is a zero of sigma g
with approach speed u = sigma (zd_d - zd_p) > 0.
"""
import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import matrix_balance

from ..cosim.contact import restitution_impulse
from ..run.excitation import require_sine
from ..run.wiring import build_models
from ..physics import ExactLTI

QD0, QD1, QP0, QP1, V, S, C = range(7)
N = 7            #: size of the combined augmented state
NX = 5           #: physical part (without the generator s, c)
NAMES = ("q_d", "q_d'", "q_p", "q_p'", "v", "s", "c")
# where the entries of a BeamSubsystem's y = [q, q', v, F, s, c] go (None: dropped)
_DRIVING = (QD0, QD1, None, None, S, C)
_PIEZO = (QP0, QP1, V, None, S, C)


def _embed_row(row, where):
    out = np.zeros(N)
    for i, j in enumerate(where):
        if j is not None:
            out[j] += row[i]
    return out


def _embed_matrix(a, where, rows=None):
    out = np.zeros((N, N))
    for i, ii in enumerate(where):
        if ii is None or (rows is not None and i not in rows):
            continue
        for j, jj in enumerate(where):
            if jj is not None:
                out[ii, jj] += a[i, j]
    return out


class Flow:
    """Exact flow of y' = A y: ExactLTI for single steps (and energy integrals), plus a
    vectorised spectral evaluation for sampling a segment at many times."""

    def __init__(self, matrix, forms):
        self.matrix = np.asarray(matrix, dtype=float)
        self.lti = ExactLTI(self.matrix, forms)
        self._spectral = None     # the sampler's eigendecomposition, made when first needed
        self._ready = False

    def _prepare(self):
        _, (scale, _) = matrix_balance(self.matrix, permute=False, separate=True)
        balanced = self.matrix / scale[:, None] * scale[None, :]
        values, vectors = np.linalg.eig(balanced)
        if np.linalg.cond(vectors) < 1e7:
            self._spectral = (scale, values, vectors, np.linalg.inv(vectors))
        self._ready = True

    def transition(self, h: float) -> np.ndarray:
        return self.lti.transition(float(h))

    def __call__(self, y, h: float) -> np.ndarray:
        return self.transition(h) @ y

    def step(self, y, h: float):
        return self.lti.step(y, float(h))

    def sample(self, y0, taus) -> np.ndarray:
        """y(tau) for every tau in ``taus`` (rows), from y(0) = y0."""
        taus = np.asarray(taus, dtype=float)
        if not self._ready:
            self._prepare()
        if self._spectral is None:
            # defective matrix (e.g. the stuck flow): march with one transition per spacing
            out = np.empty((len(taus), len(y0)))
            cache = {}
            y, last = np.asarray(y0, dtype=float), 0.0
            for i, tau in enumerate(taus):
                dt = round(float(tau - last), 15)
                if dt not in cache:
                    cache[dt] = self.transition(dt) if dt else np.eye(len(y0))
                y = cache[dt] @ y
                out[i], last = y, tau
            return out
        scale, values, vectors, inverse = self._spectral
        coeff = inverse @ (np.asarray(y0, dtype=float) / scale)
        modal = np.exp(np.outer(taus, values)) * coeff[None, :]
        return (modal @ vectors.T).real * scale[None, :]


@dataclass(frozen=True)
class Reset:
    """The impact in direction ``direction``: y+ = matrix @ y- (velocities only)."""

    direction: float
    matrix: np.ndarray


class CoupledSystem:
    """Both beams of a config between impacts, exact, over the combined state y.

    ``config`` is a validated config (``load_config``); ``frequency`` (Hz) overrides
    excitation.frequency_hz.
    """

    def __init__(self, config: dict, frequency: float | None = None):
        require_sine(config, "the periodic-orbit analysis")
        # a new top level and excitation section; the other sections are only read
        config = dict(config, excitation=dict(config["excitation"]))
        if frequency is not None:
            config["excitation"]["frequency_hz"] = float(frequency)
        self.config = config
        models = build_models(config)
        self.driving, self.piezo = models["driving"], models["piezo"]
        self.controller = models["controller"]
        contact = config["contact"]
        self.mode = contact["mode"]
        self.restitution = contact["restitution"]
        self.rest_gap = contact["gap_m"]
        self.stick_velocity = contact["stick_velocity_m_per_s"]
        self.frequency = config["excitation"]["frequency_hz"]
        self.amplitude = config["excitation"]["amplitude_m"]
        self.omega = 2.0 * math.pi * self.frequency
        self.period = 1.0 / self.frequency
        if self.driving.model.electrical is not None:
            raise ValueError("the driving beam must not carry electrics")

        a_d, a_p = self.driving.state_matrix(), self.piezo.state_matrix()
        # beam rows from their own matrices, the generator rows once (they are identical)
        m = _embed_matrix(a_d, _DRIVING, rows=(0, 1)) + _embed_matrix(a_p, _PIEZO, rows=(0, 1, 2))
        m[S:, :] = _embed_matrix(a_p, _PIEZO, rows=(4, 5))[S:, :]
        assert np.allclose(_embed_matrix(a_d, _DRIVING, rows=(4, 5))[S:, :], m[S:, :])
        self.matrix = m
        self.zd_row = _embed_row(self.driving.tip_position_row(), _DRIVING)
        self.vd_row = _embed_row(self.driving.tip_velocity_row(), _DRIVING)
        self.zp_row = _embed_row(self.piezo.tip_position_row(), _PIEZO)
        self.vp_row = _embed_row(self.piezo.tip_velocity_row(), _PIEZO)
        self.gap_row = self.zp_row - self.zd_row           # g = gap_row @ y + rest_gap
        self.gap_rate_row = self.gap_row @ m                # g'
        self.gap_accel_row = self.gap_rate_row @ m          # g'' (free flight)
        forms = self.piezo.quadratic_forms()
        self.power_form = _embed_matrix(forms["energy_harvested"], _PIEZO)
        self.flow = Flow(m, {"energy_harvested": self.power_form})
        self.masses = (self.driving.model.effective_tip_mass, self.piezo.model.effective_tip_mass)
        self._resets = {}
        self._stuck = None
        self._phases = None
        # fastest free oscillation: sets the scan step of event searches
        rates = np.abs(np.linalg.eigvals(m[:NX, :NX]))
        self.fastest_period = 2.0 * math.pi / max(rates.max(), self.omega)

    # --- the impact --------------------------------------------------------------------
    def reset(self, direction: float = 1.0) -> Reset:
        """Linear reset map of an impact in ``direction`` (cached)."""
        direction = 1.0 if direction >= 0 else -1.0
        hit = self._resets.get(direction)
        if hit is not None:
            return hit
        md, mp, e = *self.masses, self.restitution
        # restitution_impulse is linear in (vd, vp): its columns from unit velocities
        cols = [restitution_impulse(1.0, 0.0, md, mp, e, direction),
                restitution_impulse(0.0, 1.0, md, mp, e, direction)]
        a = np.array([[cols[0].vd_after, cols[1].vd_after],
                      [cols[0].vp_after, cols[1].vp_after]])
        w = np.vstack([self.vd_row, self.vp_row])           # tip velocities over y
        # a velocity change dz' of a tip is dq' = dz' / T (the base velocity is continuous)
        e_cols = np.zeros((N, 2))
        e_cols[QD1, 0] = 1.0 / self.driving.model.tip_gain
        e_cols[QP1, 1] = 1.0 / self.piezo.model.tip_gain
        r = np.eye(N) + e_cols @ (a - np.eye(2)) @ w
        check = restitution_impulse(0.3, -0.7, md, mp, e, direction)
        assert np.allclose(a @ [0.3, -0.7], [check.vd_after, check.vp_after])
        out = Reset(direction, r)
        self._resets[direction] = out
        return out

    def impact(self, y_minus, direction: float = 1.0):
        """(y+, ImpactOutcome) of an impact at state y- (from restitution_impulse itself)."""
        vd, vp = float(self.vd_row @ y_minus), float(self.vp_row @ y_minus)
        outcome = restitution_impulse(vd, vp, *self.masses, self.restitution,
                                      1.0 if direction >= 0 else -1.0)
        return self.reset(direction).matrix @ y_minus, outcome

    # --- sticking (used by the event-driven simulation only) ----------------------------
    def stuck_flow(self) -> tuple[Flow, np.ndarray]:
        """(flow while the tips move together, row of the contact force lambda over y).

        The contact force enters each beam through its F column of state_matrix(), -lambda
        on the driving tip and +lambda on the piezo tip; lambda keeps g'' = 0, so it is
        linear in y: lambda = k y with k = -(g'' row) / (g' row . B), and the stuck flow is
        y' = (M + B k) y; it keeps g and g' constant (g' row . B != 0, g row . B = 0).
        """
        if self._stuck is None:
            a_d, a_p = self.driving.state_matrix(), self.piezo.state_matrix()
            b = np.zeros(N)
            b[QD1] = -a_d[1, 3]
            b[QP1] = a_p[1, 3]
            b[V] = a_p[2, 3]
            k = -self.gap_accel_row / float(self.gap_rate_row @ b)
            m = self.matrix + np.outer(b, k)
            self._stuck = (Flow(m, {"energy_harvested": self.power_form}), k)
        return self._stuck

    # --- helpers -----------------------------------------------------------------------
    def generator(self, t: float) -> np.ndarray:
        """(s, c) at time t: the beams' own sine base (``physics.base_motion.SineBase``)."""
        y = np.empty(2)
        self.driving.base.write_generator(y, 0, t)
        return y

    def augment(self, x, t: float) -> np.ndarray:
        return np.concatenate([np.asarray(x, dtype=float)[:NX], self.generator(t)])

    def gap(self, y) -> float:
        return float(self.gap_row @ y) + self.rest_gap

    def gap_rate(self, y) -> float:
        return float(self.gap_rate_row @ y)

    def tips(self, y) -> dict:
        """Absolute tip positions/velocities (m, m/s), voltage (V) of a state."""
        return {"zd": float(self.zd_row @ y), "vd": float(self.vd_row @ y),
                "zp": float(self.zp_row @ y), "vp": float(self.vp_row @ y),
                "v": float(y[V]), "zb": float(y[S])}

    def from_tips(self, t: float, zd: float, vd: float, zp: float, vp: float,
                  voltage: float = 0.0) -> np.ndarray:
        """y at time t from absolute tip values (as BeamSubsystem.set_initial does)."""
        y = self.augment(np.zeros(NX), t)
        td, tp = self.driving.model.tip_gain, self.piezo.model.tip_gain
        y[QD0] = (zd - self.zd_row @ y) / td
        y[QD1] = (vd - self.vd_row @ y) / td
        y[QP0] = (zp - self.zp_row @ y) / tp
        y[QP1] = (vp - self.vp_row @ y) / tp
        y[V] = voltage if self.piezo.model.electrical is not None else 0.0
        return y

    def initial_values(self, t: float, y) -> dict:
        """The config [initial] section that starts the co-simulation in state y at t."""
        d = self.tips(y)
        return {"driving_z_m": d["zd"], "driving_zdot_m_per_s": d["vd"],
                "piezo_z_m": d["zp"], "piezo_zdot_m_per_s": d["vp"], "voltage_v": d["v"]}

    def engaged(self, t: float) -> bool:
        """Controlled mode: do the tips overlap at time t (always True otherwise)?"""
        if self.mode != "controlled":
            return True
        return self.controller.engaged(self.driving.base.motion(t)[0])

    def engagement_phases(self):
        """Controlled mode: engaged intervals of one excitation period as a list of
        (start, end) times in [0, T), located by bisection to rounding."""
        if self._phases is not None:
            return self._phases
        if self.mode != "controlled":
            self._phases = [(0.0, self.period)]
            return self._phases
        grid = np.linspace(0.0, self.period, 4001)
        flags = np.array([self.engaged(t) for t in grid])
        switches = []
        for i in np.nonzero(flags[1:] != flags[:-1])[0]:
            lo, hi = grid[i], grid[i + 1]
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if self.engaged(mid) == flags[i]:
                    lo = mid
                else:
                    hi = mid
            switches.append((hi, not flags[i]))
        intervals, start = [], 0.0 if flags[0] else None
        for t, on in switches:
            if on:
                start = t
            elif start is not None:
                intervals.append((start, t))
                start = None
        if start is not None:
            if intervals and intervals[0][0] == 0.0:   # wraps around the period
                intervals[0] = (start - self.period, intervals[0][1])
            else:
                intervals.append((start, self.period))
        self._phases = intervals
        return intervals

    def engaged_intervals(self, t0: float, t1: float):
        """Controlled mode: engaged sub-intervals of [t0, t1] (absolute times)."""
        out = []
        k0 = math.floor(t0 / self.period) - 1
        k1 = math.floor(t1 / self.period) + 1
        for k in range(k0, k1 + 1):
            for a, b in self.engagement_phases():
                lo, hi = max(t0, a + k * self.period), min(t1, b + k * self.period)
                if hi > lo:
                    out.append((lo, hi))
        out.sort()
        merged = []
        for lo, hi in out:
            if merged and lo <= merged[-1][1] + 1e-15:
                merged[-1] = (merged[-1][0], max(hi, merged[-1][1]))
            else:
                merged.append((lo, hi))
        return merged

    def engagement_margin(self, t: float) -> float:
        """Controlled mode: signed time (s) from t to the nearest engagement switch,
        positive inside an engaged interval (inf in other modes)."""
        if self.mode != "controlled":
            return math.inf
        tm = t % self.period
        best = -math.inf
        for a, b in self.engagement_phases():
            for shift in (-self.period, 0.0, self.period):
                lo, hi = a + shift, b + shift
                inside = min(tm - lo, hi - tm)
                best = max(best, inside)
        return best

    def energy(self, y, h: float) -> float:
        """Harvested energy int v^2/R dt (J) over a free-flight step of h from y."""
        return float(self.flow.step(y, h)[1]["energy_harvested"])
