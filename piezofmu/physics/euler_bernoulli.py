"""First bending mode of a uniform Euler-Bernoulli cantilever, optionally with a tip mass
(docs/design.md, Eqs. 4.7-4.11; Erturk and Inman, Smart Mater. Struct. 18 (2009) 025009).

Without a tip mass: Phi(x) = C [cosh(b x/L) - cos(b x/L) - lam (sinh(b x/L) - sin(b x/L))],
mass normalised (int_0^L m Phi^2 dx = 1), which gives C = 1/sqrt(m L), Phi(L) = 2/sqrt(m L)
(``FirstMode`` with M_t = 0; tests/test_physics_beams.py checks it against these closed
forms).

With a point tip mass M_t (rotary inertia neglected), r = M_t / (m L): b is the first root of

    1 + cos b cosh b + b r (cos b sinh b - sin b cosh b) = 0,

the shape constant is sigma = (sinh b - sin b + b r (cosh b - cos b))
/ (cosh b + cos b + b r (sinh b - sin b)), and the normalisation is
int_0^L m Phi^2 dx + M_t Phi(L)^2 = 1. The participation (effective base forcing) is
I_1 = int_0^L m Phi dx + M_t Phi(L).
"""
from dataclasses import dataclass
from functools import cached_property
import math

import numpy as np

from . import checks

#: First root of the clamped-free frequency equation 1 + cos(b) cosh(b) = 0 (-), as brentq
#: finds it (tests/test_physics_beams.py solves it again): a literal, so that importing the
#: physics (every FMU, every sweep worker) does not import scipy.optimize.
BETA1 = 1.8751040687119611
#: Gauss-Legendre nodes and weights on [0, 1]: exact to rounding for the smooth mode shapes
#: (numpy only: scipy.integrate's compiled modules are kept out of the FMUs' import path)
_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(40)
_NODES, _WEIGHTS = 0.5 * (_NODES + 1.0), 0.5 * _WEIGHTS


def _integral(f) -> float:
    """int_0^1 f(xi) d xi for a smooth f (Gauss-Legendre, 40 nodes)."""
    return float(sum(w * f(float(x)) for x, w in zip(_NODES, _WEIGHTS)))


def frequency_equation(b: float, tip_ratio: float) -> float:
    """Left side of the clamped-free frequency equation with tip mass ratio r = M_t/(m L)."""
    return (1.0 + math.cos(b) * math.cosh(b)
            + b * tip_ratio * (math.cos(b) * math.sinh(b) - math.sin(b) * math.cosh(b)))


def eigenvalue(tip_ratio: float) -> float:
    """First root b of ``frequency_equation`` (-): BETA1 for r = 0, b^4 -> 3 / r for large r."""
    r = checks.non_negative("tip mass ratio", tip_ratio)
    if r == 0.0:
        return BETA1
    # f(0+) = 2 > 0 and f(BETA1) = BETA1 r (cos sinh - sin cosh)(BETA1) < 0: one root between
    from scipy.optimize import brentq     # here: scipy.optimize is slow to import
    return brentq(frequency_equation, 1e-3 * min(1.0, r**-0.25), BETA1, args=(r,), xtol=1e-15)


@dataclass(frozen=True)
class FirstMode:
    """The mass-normalised first mode of a cantilever of mass m L with a tip mass M_t."""

    beam_mass: float       #: m L (kg)
    length: float          #: L (m)
    tip_mass: float = 0.0  #: M_t (kg)

    def __post_init__(self):
        checks.positive("beam mass", self.beam_mass)
        checks.positive("length", self.length)
        checks.non_negative("tip_mass", self.tip_mass)

    @property
    def tip_ratio(self) -> float:
        """r = M_t / (m L) (-)."""
        return self.tip_mass / self.beam_mass

    @cached_property     # read at every quadrature node
    def beta(self) -> float:
        """First eigenvalue b (-)."""
        return eigenvalue(self.tip_ratio)

    @cached_property     # read at every quadrature node
    def sigma(self) -> float:
        """Shape constant (LAMBDA1 without a tip mass) (-)."""
        b, br = self.beta, self.beta * self.tip_ratio
        return ((math.sinh(b) - math.sin(b) + br * (math.cosh(b) - math.cos(b)))
                / (math.cosh(b) + math.cos(b) + br * (math.sinh(b) - math.sin(b))))

    def unnormalised(self, xi: float) -> float:
        """psi(xi) = cosh(b xi) - cos(b xi) - sigma (sinh(b xi) - sin(b xi)) (-)."""
        b, s = self.beta * xi, self.sigma
        return math.cosh(b) - math.cos(b) - s * (math.sinh(b) - math.sin(b))

    def _unnormalised_slope(self, xi: float) -> float:
        b, s = self.beta * xi, self.sigma
        return self.beta * (math.sinh(b) + math.sin(b) - s * (math.cosh(b) - math.cos(b)))

    @cached_property
    def scale(self) -> float:
        """C of Phi = C psi(x/L) (1/sqrt(kg)): m L int psi^2 + M_t psi(1)^2 = 1 / C^2."""
        squares = _integral(lambda xi: self.unnormalised(xi)**2)
        return 1.0 / math.sqrt(self.beam_mass * squares + self.tip_mass * self.unnormalised(1.0)**2)

    @property
    def tip_amplitude(self) -> float:
        """Phi(L) (1/sqrt(kg))."""
        return self.scale * self.unnormalised(1.0)

    @property
    def tip_slope(self) -> float:
        """Phi'(L) (1/(m sqrt(kg)))."""
        return self.scale * self._unnormalised_slope(1.0) / self.length

    @property
    def participation(self) -> float:
        """I_1 = int_0^L m Phi dx + M_t Phi(L) (sqrt(kg)): the base forcing is -I_1 zb''."""
        area = _integral(self.unnormalised)
        return self.scale * (self.beam_mass * area + self.tip_mass * self.unnormalised(1.0))

    def natural_frequency(self, bending_stiffness: float) -> float:
        """omega_1 = b^2 sqrt(YI / (m L^4)) (rad/s) for YI in N m^2 (m L the beam mass):
        the one home of the formula (``beams`` gives YI = k_eq L^3 / 3)."""
        return self.beta**2 * math.sqrt(bending_stiffness / (self.beam_mass * self.length**3))


def lumped_base_correction(tip_ratio: float) -> float:
    """Erturk and Inman's (J. Intell. Mater. Syst. Struct. 19 (2008) 1311) correction mu of
    the lumped base forcing, -mu m_eq zb'', for tip mass ratio r = M_t / (m L) (-):

        mu = (r^2 + 0.603 r + 0.08955) / (r^2 + 0.4637 r + 0.05718),

    a fit to the first mode's I_1 Phi(L) (1.566 for r = 0, -> 1 for a heavy tip mass)."""
    r = checks.non_negative("tip mass ratio", tip_ratio)
    return (r * r + 0.603 * r + 0.08955) / (r * r + 0.4637 * r + 0.05718)
