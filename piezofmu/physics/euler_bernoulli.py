"""First bending mode of a uniform Euler-Bernoulli cantilever (docs/design.md, Eqs. 4.7-4.11).

Phi(x) = C [cosh(b x/L) - cos(b x/L) - lam (sinh(b x/L) - sin(b x/L))], mass normalised
(int_0^L m Phi^2 dx = 1), which gives C = 1/sqrt(m L) and Phi(L) = 2/sqrt(m L).
"""
import math

from scipy.optimize import brentq

#: First root of the clamped-free frequency equation 1 + cos(b) cosh(b) = 0 (-).
BETA1 = brentq(lambda b: 1.0 + math.cos(b) * math.cosh(b), 1.5, 2.5, xtol=1e-15)
#: Mode shape constant (sinh b - sin b) / (cosh b + cos b) (-).
LAMBDA1 = (math.sinh(BETA1) - math.sin(BETA1)) / (math.cosh(BETA1) + math.cos(BETA1))


def shape(xi: float) -> float:
    """Unnormalised mode shape at xi = x / L (C = 1); equals 2 at the tip."""
    b = BETA1 * xi
    return math.cosh(b) - math.cos(b) - LAMBDA1 * (math.sinh(b) - math.sin(b))


def shape_slope(xi: float) -> float:
    """d(shape)/d(xi) at xi = x / L (C = 1, so divide by L for d/dx)."""
    b = BETA1 * xi
    return BETA1 * (math.sinh(b) + math.sin(b) - LAMBDA1 * (math.cosh(b) - math.cos(b)))


#: int_0^1 shape(xi) d xi = 2 lam / b (closed form: use lam (cosh b + cos b) = sinh b - sin b).
SHAPE_INTEGRAL = 2.0 * LAMBDA1 / BETA1


def tip_amplitude(beam_mass: float) -> float:
    """Phi(L) = 2 / sqrt(m L) (1/sqrt(kg)) for a beam of total mass m L (kg)."""
    return shape(1.0) / math.sqrt(beam_mass)


def tip_slope(beam_mass: float, length: float) -> float:
    """Phi'(L) (1/(m sqrt(kg))) of the mass-normalised mode."""
    return shape_slope(1.0) / (math.sqrt(beam_mass) * length)


def participation(beam_mass: float) -> float:
    """I_1 = int_0^L m Phi dx = sqrt(m L) * 2 lam / b (sqrt(kg))."""
    return math.sqrt(beam_mass) * SHAPE_INTEGRAL


def natural_frequency(bending_stiffness: float, beam_mass: float, length: float) -> float:
    """omega_1 = b^2 sqrt(YI / (m L^4)) (rad/s), with m L = beam_mass (kg), YI in N m^2."""
    return BETA1**2 * math.sqrt(bending_stiffness / (beam_mass * length**3))
