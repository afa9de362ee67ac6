"""One structural model shared by both beams: a single coordinate q with an optional RC load.

Every beam here, lumped or modal, is written in one form (SI units):

    m_q q'' + c_q q' + k_q q + theta_m v = T F - be I_q zb''     (mechanics)
    C_p v' + v / R = theta q'                                   (electrics, piezo only)
    z = be zb + T q                                             (absolute tip position)

with zb the base displacement, be = 1 for a base-excited beam (0 for a fixed base), F the
force on the tip and T the tip gain. Lumped (Eqs. 3.9, 3.17): q = relative tip deflection,
m_q = m_eq, I_q = mu m_eq, T = 1, with mu Erturk and Inman's (2008) correction of the base
forcing of a cantilever (1.566 without a tip mass; mu = 1: a point mass on a spring). Euler-Bernoulli first mode (Eq. 4.9): q = eta, m_q = 1,
k_q = omega_1^2, I_q = I_1, T = Phi(L). A tip force enters the mechanics with the same gain
T that maps q to the tip (virtual work), so the effective tip mass is m_q / T^2.

theta_m equals theta with backward coupling and 0 without it (docs/design.md switch).
"""
from dataclasses import dataclass

import math

from . import checks, euler_bernoulli as eb

LUMPED = "lumped"
EULER_BERNOULLI = "euler_bernoulli"
STRUCTURAL_MODELS = (LUMPED, EULER_BERNOULLI)
#: Rayleigh mass factor of the static tip-load deflection shape (Eq. 3.8).
RAYLEIGH_MASS_FACTOR = 33.0 / 140.0


@dataclass(frozen=True)
class Electrical:
    """Piezoelectric coupling in the q coordinate and its resistive load."""

    theta: float          #: coupling in the q coordinate (N/V lumped; sqrt(kg) m/(s^2 V) modal)
    capacitance: float    #: C_p (F)
    resistance: float     #: R (ohm)
    backward_coupling: bool = True

    def __post_init__(self):
        checks.finite("coupling", self.theta)
        checks.positive("capacitance", self.capacitance)
        checks.positive("resistance", self.resistance)


@dataclass(frozen=True)
class StructuralModel:
    """Coefficients of the common single-coordinate form above (see module docstring)."""

    kind: str             #: "lumped" or "euler_bernoulli"
    mass_q: float         #: m_q (kg lumped; 1 modal)
    damping_q: float      #: c_q (N s/m lumped; 1/s modal)
    stiffness_q: float    #: k_q (N/m lumped; 1/s^2 modal)
    tip_gain: float       #: T: tip deflection per unit q (1 lumped; 1/sqrt(kg) modal)
    base_inertia: float   #: I_q: base-acceleration coupling (kg lumped; sqrt(kg) modal)
    rigid_mass: float     #: total moving mass that follows the base rigidly (kg)
    base_excited: bool
    electrical: Electrical | None = None

    @property
    def effective_tip_mass(self) -> float:
        """Mass (kg) that an impulse at the tip sees: m_q / T^2."""
        return self.mass_q / self.tip_gain**2

    @property
    def natural_frequency(self) -> float:
        """Short-circuit undamped natural frequency sqrt(k_q/m_q) (rad/s)."""
        return math.sqrt(self.stiffness_q / self.mass_q)


def lumped(mass: float, stiffness: float, damping_ratio: float, *, base_excited: bool,
           electrical: Electrical | None = None, base_correction: float = 1.0,
           rigid_mass: float | None = None) -> StructuralModel:
    """Lumped (Rayleigh) tip model from m_eq (kg), k_eq (N/m) and a damping ratio (-).

    ``base_correction`` mu scales the base forcing to -mu m_eq zb''; ``rigid_mass`` (kg,
    default m_eq) is the whole moving mass, which only enters the energy ledger."""
    m = checks.positive("mass", mass)
    k = checks.positive("stiffness", stiffness)
    zeta = checks.damping_ratio("damping_ratio", damping_ratio)
    mu = checks.positive("base_correction", base_correction)
    rigid = m if rigid_mass is None else checks.positive("rigid mass", rigid_mass)
    return StructuralModel(LUMPED, m, 2.0 * zeta * math.sqrt(k * m), k, 1.0, mu * m, rigid,
                           bool(base_excited), electrical)


def modal(beam_mass: float, omega1: float, damping_ratio: float, *, base_excited: bool,
          electrical: Electrical | None = None, tip_mass: float = 0.0) -> StructuralModel:
    """Mass-normalised first cantilever mode from the beam mass m L (kg), omega_1 (rad/s)
    and a tip mass M_t (kg).

    ``electrical.theta`` must already be in the modal coordinate.
    """
    mass = checks.positive("mass", beam_mass)
    w1 = checks.positive("natural frequency", omega1)
    zeta = checks.damping_ratio("damping_ratio", damping_ratio)
    mode = eb.FirstMode(mass, 1.0, tip_mass)      # the length does not enter Phi(L) or I_1
    return StructuralModel(EULER_BERNOULLI, 1.0, 2.0 * zeta * w1, w1**2,
                           mode.tip_amplitude, mode.participation, mass + tip_mass,
                           bool(base_excited), electrical)


def check_kind(kind: str) -> str:
    """Return ``kind`` if it names a structural model, else raise ValueError."""
    if kind not in STRUCTURAL_MODELS:
        raise ValueError(f"model must be one of {', '.join(STRUCTURAL_MODELS)}, got {kind!r}")
    return kind
