"""Contact rules at the master level (docs/design.md, "Contact"), public for any master:

* ``gap(z_lower, z_upper, rest_gap)``: the gap between the tips (the sign convention);
* ``restitution_impulse(...)``: Newton restitution between the two effective tip masses,
  as an ``ImpactOutcome`` whose ``impulse`` goes to the upper FMU's ``impulse`` input and
  its negative to the lower one's;
* ``accumulation_time(...)``: when a chatter sequence would accumulate.

``examples/own_master.py`` is a complete master built on them with fmpy alone.
"""
from dataclasses import dataclass


@dataclass(frozen=True)
class ImpactOutcome:
    """Velocities (m/s) before and after an impact, and the impulse J (N s) on the upper tip."""

    vd_before: float
    vp_before: float
    vd_after: float
    vp_after: float
    impulse: float


def gap(z_lower: float, z_upper: float, rest_gap: float) -> float:
    """g = z_upper - z_lower + rest_gap (m): positive while the tips are apart.

    z_lower, z_upper: absolute tip displacements (m), each measured from its own tip's rest
    position; the lower (driving) tip rests ``rest_gap`` below the upper one, so g = rest_gap
    at rest and the tips touch at g = 0 (docs/design.md fixes the dissertation's "- delta").
    """
    return z_upper - z_lower + rest_gap


def restitution_impulse(vd: float, vp: float, m_d: float, m_p: float, e: float,
                        direction: float = 1.0) -> ImpactOutcome:
    """Impact of the lower tip (velocity vd, mass m_d) on the upper one (vp, m_p).

    ``direction`` = +1 when the lower tip strikes upward, -1 for a downward strike (pluck
    mode). Approach speed u = direction (vd - vp) > 0; J = (1 + e) u / (1/m_d + 1/m_p)
    (Eq. 3.29), applied +J direction to the upper tip and -J direction to the lower tip, so
    momentum is conserved and the relative velocity becomes -e times what it was.
    Velocities in m/s, masses in kg (the FMUs' ``zdot`` and ``m_eff``), e in [0, 1].
    A master sets ``impulse`` (N s, = direction J) on the upper FMU's ``impulse`` input and
    ``-impulse`` on the lower one's; the FMUs apply them at the start of their next doStep.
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
