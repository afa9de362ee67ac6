"""Contact rules at the master level (docs/design.md, "Contact"): Newton restitution between
two effective tip masses, and the sticking force of two bodies held together."""
from dataclasses import dataclass


@dataclass(frozen=True)
class ImpactOutcome:
    """Velocities (m/s) before and after an impact, and the impulse J (N s) on the upper tip."""

    vd_before: float
    vp_before: float
    vd_after: float
    vp_after: float
    impulse: float


def restitution_impulse(vd: float, vp: float, m_d: float, m_p: float, e: float,
                        direction: float = 1.0) -> ImpactOutcome:
    """Impact of the lower tip (velocity vd, mass m_d) on the upper one (vp, m_p).

    ``direction`` = +1 when the lower tip strikes upward, -1 for a downward strike (pluck
    mode). Approach speed u = direction (vd - vp) > 0; J = (1 + e) u / (1/m_d + 1/m_p)
    (Eq. 3.29), applied +J direction to the upper tip and -J direction to the lower tip, so
    momentum is conserved and the relative velocity becomes -e times what it was.
    """
    u = direction * (vd - vp)
    j = (1.0 + e) * u / (1.0 / m_d + 1.0 / m_p)
    return ImpactOutcome(vd, vp, vd - direction * j / m_d, vp + direction * j / m_p,
                         direction * j)


def accumulation_time(e: float, closing_speed: float, pressing_acceleration: float) -> float:
    """Time (s) until a chatter sequence accumulates (Budd and Dux 1994):
    dt_inf = 2 e u / ((1 - e) |a|) for closing speed u and a relative acceleration a < 0
    pressing the tips together; infinite when a >= 0 or e = 1."""
    if pressing_acceleration >= 0.0 or e >= 1.0:
        return float("inf")
    return 2.0 * e * closing_speed / ((1.0 - e) * abs(pressing_acceleration))
