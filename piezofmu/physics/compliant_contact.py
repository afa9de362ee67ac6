"""Compliant contact between the two tips: the Hunt-Crossley force law.

The orchestrator treats a contact as an instantaneous impact (Newton restitution at the
master level, docs/design.md "Contact"). Co-simulation tools without master-level events need a
contact *force* instead, computed from the tip motions by its own FMU (``ContactForce``).

Geometry (the sign convention of ``cosim.master``): each tip displacement z is measured
from its own rest position, and the lower (driving) tip rests ``rest_gap`` below the upper
(piezo) tip, so the gap is g = z_upper - z_lower + rest_gap. The penetration is
d = -g = z_lower - z_upper - rest_gap and its rate d' = zdot_lower - zdot_upper.

Force law (Hunt and Crossley 1975), while d > 0 and F > 0, else F = 0:

    F = k_c d^n (1 + chi d'),

with contact stiffness k_c (N/m^n), exponent n (3/2 for Hertz, 1 for a linear spring) and
hysteresis damping chi (s/m). F pushes the tips apart: +F on the upper tip, -F on the lower.

Damping from the coefficient of restitution e. chi = alpha / u0, where u0 is the approach
speed latched at contact onset (d crossing 0) and alpha depends on e only. For two bodies
of reduced mass mu and no other force during the contact, mu d'' = -F; with
W = k_c d^(n+1) / ((n+1) mu), s = d' / u0 and w = W / u0^2 this becomes

    s ds/dw = -(1 + alpha s),

which holds for any k_c, n and mu: the restitution depends on alpha alone. Integrating over
compression (s: 1 -> 0) and restitution (s: 0 -> -e, back to w = 0) gives
int_{-e}^{1} s / (1 + alpha s) ds = 0, that is

    alpha (1 + e) = ln((1 + alpha) / (1 - alpha e)),

the exact restitution relation of the Hunt-Crossley model (Carvalho and Martins 2019,
"Exact restitution and generalizations for the Hunt-Crossley contact model", Mechanism and
Machine Theory 139, 174-194). Its positive root lies in (0, 1/e): 1 + alpha d'/u0 stays
positive down to d' = -e u0, so the force does not turn adhesive before separation. This
module solves it for alpha (``hysteresis_factor``). The usual closed-form approximations
of the same family chi = alpha(e)/u0 are less accurate away from e = 1; the restitution
they actually give for a configured e = 0.6 (integrated with the relation above):
Hunt and Crossley 1975, alpha = 3(1 - e)/2: 0.712; Lankarani and Nikravesh 1990,
alpha = 3(1 - e^2)/4: 0.756; Flores et al. 2011, alpha = 8(1 - e)/(5 e): 0.577. The exact
alpha gives 0.600 (``tests/test_ssp.py`` checks it with solve_ivp).

Contact onset and the latched u0 are state: a contact starts when d becomes > 0 (with the
gate ``engaged`` open) and ends when d <= 0 or the gate closes. u0 is the penetration rate
at onset, at least ``min_approach_speed``: a grazing contact (u0 -> 0) would otherwise get
an unbounded damping coefficient k_c d^n alpha / u0.
"""
from dataclasses import dataclass, field
import math

from . import checks

#: alpha (1 + e) = ln((1 + alpha)/(1 - alpha e)) is solved to this relative accuracy.
_RTOL = 1e-14


def _restitution_residual(alpha: float, e: float) -> float:
    """ln((1 + alpha)/(1 - alpha e)) - alpha (1 + e): < 0 below the root, > 0 above."""
    return math.log1p(alpha) - math.log1p(-alpha * e) - alpha * (1.0 + e)


def hysteresis_factor(restitution: float) -> float:
    """alpha = chi u0 (dimensionless) of the Hunt-Crossley law for restitution e in (0, 1].

    The positive root of alpha (1 + e) = ln((1 + alpha)/(1 - alpha e)); 0 for e = 1 and
    about 1/e for small e. Raises ValueError for e outside (0, 1].
    """
    e = float(restitution)
    if not (math.isfinite(e) and 0.0 < e <= 1.0):
        raise ValueError(f"restitution must be in (0, 1], got {restitution!r}")
    if e == 1.0:
        return 0.0
    # Small alpha: the residual is alpha^2 [(e^2 - 1)/2 + alpha (1 + e^3)/3 + O(alpha^2)],
    # so the root is near 3 (1 - e^2) / (2 (1 + e^3)) (Hunt and Crossley's 3(1 - e)/2 as
    # e -> 1). Beyond the reach of the root finder's resolution, use that.
    estimate = 1.5 * (1.0 - e * e) / (1.0 + e**3)
    if 1.0 - e < 1e-7:
        return estimate
    lo = 0.5 * min(estimate, 1.0 / e)
    while _restitution_residual(lo, e) >= 0.0:
        lo *= 0.5
    hi = (1.0 - 1e-15) / e      # the residual -> +inf as alpha -> 1/e
    if _restitution_residual(hi, e) <= 0.0:
        return hi                # root within 1e-15 relative of 1/e (very small e)
    from scipy.optimize import brentq     # here: scipy.optimize is slow to import
    return brentq(_restitution_residual, lo, hi, args=(e,), xtol=1e-300, rtol=_RTOL,
                  maxiter=200)


def hunt_crossley_restitution(alpha: float) -> float:
    """The restitution e that a given alpha = chi u0 produces (the inverse relation)."""
    alpha = checks.non_negative("alpha", alpha)
    if alpha == 0.0:
        return 1.0
    # e in (0, 1/alpha): alpha (1 + e) - ln(1 + alpha) + ln(1 - alpha e) = 0
    top = min(1.0, (1.0 - 1e-15) / alpha)
    if _restitution_residual(alpha, top) <= 0.0:
        return top               # within 1e-15 relative of 1/alpha (very large alpha)
    from scipy.optimize import brentq
    return brentq(lambda e: -_restitution_residual(alpha, e), 1e-300, top, xtol=1e-300,
                  rtol=_RTOL, maxiter=200)


@dataclass(frozen=True)
class ContactPoint:
    """Where the contact is at one instant: penetration d (m) and its rate d' (m/s)."""

    penetration: float
    rate: float


@dataclass(frozen=True)
class CompliantContact:
    """Hunt-Crossley contact between the lower (driving) and upper (piezo) tip.

    Parameters in SI units: ``stiffness`` k_c (N/m^n), ``exponent`` n (>= 1; 1.5 Hertz,
    1 linear), ``restitution`` e in (0, 1], ``rest_gap`` (m, >= 0: the lower tip rests this
    far below the upper one), ``min_approach_speed`` (m/s, > 0: floor of the latched u0).
    """

    stiffness: float
    exponent: float = 1.5
    restitution: float = 0.6
    rest_gap: float = 0.0
    min_approach_speed: float = 1.0e-3
    alpha: float = field(init=False)

    def __post_init__(self):
        checks.positive("stiffness", self.stiffness)
        exponent = checks.finite("exponent", self.exponent)
        if exponent < 1.0:
            raise ValueError(f"exponent must be >= 1 (allowed range [1, inf)), got {exponent!r}")
        checks.non_negative("rest_gap", self.rest_gap)
        checks.positive("min_approach_speed", self.min_approach_speed)
        object.__setattr__(self, "alpha", hysteresis_factor(self.restitution))

    def point(self, z_lower: float, zdot_lower: float, z_upper: float,
              zdot_upper: float) -> ContactPoint:
        """Penetration d = z_lower - z_upper - rest_gap and d' from the tip motions."""
        return ContactPoint(z_lower - z_upper - self.rest_gap, zdot_lower - zdot_upper)

    def approach_speed(self, point: ContactPoint, latched: float | None) -> float | None:
        """u0 for this instant: ``latched`` while a contact lasts, the current rate (at
        least ``min_approach_speed``) at its onset, None when the tips are apart."""
        if point.penetration <= 0.0:
            return None
        if latched is not None:
            return latched
        return max(point.rate, self.min_approach_speed)

    def damping(self, approach_speed: float) -> float:
        """chi = alpha / u0 (s/m)."""
        return self.alpha / approach_speed

    def force(self, point: ContactPoint, approach_speed: float | None) -> float:
        """F (N) >= 0 pushing the tips apart; 0 when apart or when F would pull."""
        if point.penetration <= 0.0 or approach_speed is None:
            return 0.0
        elastic = self.stiffness * point.penetration ** self.exponent
        return max(elastic * (1.0 + self.damping(approach_speed) * point.rate), 0.0)

    def contact_duration(self, reduced_mass: float, approach_speed: float) -> float:
        """Duration (s) of a free two-body collision, to choose a step size.

        Elastic (e = 1) value: pi sqrt(mu / k) for n = 1; for general n the half period of
        mu d'' = -k d^n from d' = u0, 2 int_0^dmax dd / d'(d)
        = 2 (dmax / u0) B(1/(n+1), 1/2) / (n+1) with dmax = ((n+1) mu u0^2 / (2 k))^(1/(n+1)).
        Damping (e < 1) lengthens the restitution phase; it is not included.
        """
        mu = checks.positive("reduced_mass", reduced_mass)
        u0 = checks.positive("approach_speed", approach_speed)
        n = self.exponent
        dmax = ((n + 1.0) * mu * u0**2 / (2.0 * self.stiffness)) ** (1.0 / (n + 1.0))
        a = 1.0 / (n + 1.0)
        beta = math.gamma(a) * math.gamma(0.5) / math.gamma(a + 0.5)
        return 2.0 * dmax / u0 * beta / (n + 1.0)
