"""Build the two beams' structural models from geometry and materials or from lumped values.

Formulas (docs/design.md, SI units): lumped stiffness k = 3 YI / L^3 and Rayleigh mass
m_eq = (33/140) m L (Eqs. 3.6, 3.8); bimorph stiffness with Y_p restored in Eq. 3.6b;
e31 = d31 Y_p and eps33S = eps33T - d31^2 Y_p (Eq. 2.10); series bimorph coupling
theta = e31 b (t_s + t_p) / 2 * shape'(L), which is 3 e31 b (t_s + t_p) / (4 L) for the
static tip-load shape (Eq. 3.11 corrected) and uses Phi'(L) for the first mode (Eq. 4.9);
C_p = eps33S b L / (2 t_p) (Eq. 3.13).
"""
from dataclasses import dataclass
from functools import cached_property

from . import checks, euler_bernoulli as eb
from .model import (EULER_BERNOULLI, RAYLEIGH_MASS_FACTOR, Electrical, StructuralModel,
                    check_kind, lumped, modal)

#: slope at the tip of the static tip-load shape psi(x) = (3 x^2 L - x^3) / (2 L^3), times L.
STATIC_SHAPE_TIP_SLOPE = 1.5


@dataclass(frozen=True)
class BeamGeometry:
    """Homogeneous rectangular cantilever (the soft driving beam). Lengths in m."""

    length: float
    width: float
    thickness: float
    density: float        #: kg/m^3
    youngs_modulus: float  #: Pa

    def __post_init__(self):
        for name in ("length", "width", "thickness", "density", "youngs_modulus"):
            checks.positive(name, getattr(self, name))

    @property
    def mass(self) -> float:
        """Total beam mass (kg)."""
        return self.density * self.width * self.thickness * self.length

    @property
    def bending_stiffness(self) -> float:
        """YI (N m^2), I = b t^3 / 12."""
        return self.youngs_modulus * self.width * self.thickness**3 / 12.0


@dataclass(frozen=True)
class BimorphGeometry:
    """Series-connected bimorph: two piezo layers of thickness t_p on a substrate t_s."""

    length: float
    width: float
    piezo_thickness: float       #: t_p, each layer (m)
    substrate_thickness: float   #: t_s (m)
    piezo_density: float         #: kg/m^3
    substrate_density: float     #: kg/m^3
    piezo_youngs_modulus: float  #: Y_p (Pa)
    substrate_youngs_modulus: float  #: Y_s (Pa)
    d31: float                   #: piezoelectric strain constant (m/V, usually < 0)
    permittivity_t: float        #: eps33 at constant stress (F/m)

    def __post_init__(self):
        for name in ("length", "width", "piezo_thickness", "substrate_thickness",
                     "piezo_density", "substrate_density", "piezo_youngs_modulus",
                     "substrate_youngs_modulus", "permittivity_t"):
            checks.positive(name, getattr(self, name))
        checks.finite("d31", self.d31)
        if self.permittivity_s <= 0.0:
            raise ValueError(
                "permittivity_t must exceed d31^2 * piezo_youngs_modulus = "
                f"{self.d31**2 * self.piezo_youngs_modulus!r} F/m (so that eps33S > 0), "
                f"got {self.permittivity_t!r}")

    @property
    def e31(self) -> float:
        """Plane-stress piezoelectric constant e31 = d31 Y_p (C/m^2), Eq. 2.10b."""
        return self.d31 * self.piezo_youngs_modulus

    @property
    def permittivity_s(self) -> float:
        """eps33 at constant strain, eps33T - d31^2 Y_p (F/m), Eq. 2.10c."""
        return self.permittivity_t - self.d31**2 * self.piezo_youngs_modulus

    @property
    def mass(self) -> float:
        """Total mass (kg): (2 rho_p t_p + rho_s t_s) b L."""
        return ((2 * self.piezo_density * self.piezo_thickness
                 + self.substrate_density * self.substrate_thickness)
                * self.width * self.length)

    @property
    def bending_stiffness(self) -> float:
        """Composite YI (N m^2) = b [Y_s t_s^3 + Y_p (8 t_p^3 + 12 t_p^2 t_s + 6 t_s^2 t_p)] / 12."""
        tp, ts = self.piezo_thickness, self.substrate_thickness
        return self.width * (self.substrate_youngs_modulus * ts**3 + self.piezo_youngs_modulus
                             * (8 * tp**3 + 12 * tp**2 * ts + 6 * ts**2 * tp)) / 12.0

    @property
    def capacitance(self) -> float:
        """Series-connection capacitance C_p = eps33S b L / (2 t_p) (F), Eq. 3.13."""
        return self.permittivity_s * self.width * self.length / (2 * self.piezo_thickness)

    def coupling(self, tip_slope: float) -> float:
        """theta = e31 b (t_s + t_p) / 2 * shape'(L) for a shape with slope ``tip_slope`` (1/m)."""
        return (self.e31 * self.width * (self.substrate_thickness + self.piezo_thickness) / 2.0
                * tip_slope)


def _beam_mass_from_lumped(mass: float, tip_mass: float) -> float:
    """Beam mass m L (kg) of the uniform cantilever whose lumped m_eq (tip mass included) is
    ``mass``: m_eq = (33/140) m L + M_t."""
    checks.positive("mass", mass)
    if not 0.0 <= tip_mass < mass:
        raise ValueError(f"tip_mass must be in [0, mass = {mass!r}) kg (the lumped mass "
                         f"includes it), got {tip_mass!r}")
    return (mass - tip_mass) / RAYLEIGH_MASS_FACTOR


@dataclass(frozen=True)
class Cantilever:
    """What every beam builder needs: beam mass m L (kg), tip mass M_t (kg), k_eq = 3 YI/L^3
    (N/m) and the length (m; only the coupling of a geometry needs it)."""

    beam_mass: float
    tip_mass: float
    stiffness: float
    length: float = 1.0

    @classmethod
    def of(cls, geometry, tip_mass, mass, stiffness):
        if geometry is not None:
            return cls(geometry.mass, checks.non_negative("tip_mass", tip_mass),
                       3 * geometry.bending_stiffness / geometry.length**3, geometry.length)
        return cls(_beam_mass_from_lumped(mass, tip_mass), tip_mass,
                   checks.positive("stiffness", stiffness))

    @cached_property     # its eigenvalue is a root search
    def mode(self) -> eb.FirstMode:
        return eb.FirstMode(self.beam_mass, self.length, self.tip_mass)

    @property
    def omega1(self) -> float:
        """First natural frequency (rad/s), of YI = k_eq L^3 / 3."""
        return self.mode.natural_frequency(self.stiffness * self.length**3 / 3)

    def lumped(self, damping_ratio, base_excited, base_correction, electrical=None):
        """Lumped model: m_eq = (33/140) m L + M_t, k_eq, forcing corrected by mu if asked."""
        m_eq = RAYLEIGH_MASS_FACTOR * self.beam_mass + self.tip_mass
        if not base_correction:       # a point mass m_eq on a spring
            return lumped(m_eq, self.stiffness, damping_ratio, base_excited=base_excited,
                          electrical=electrical)
        return lumped(m_eq, self.stiffness, damping_ratio, base_excited=base_excited,
                      electrical=electrical,
                      base_correction=eb.lumped_base_correction(self.tip_mass / self.beam_mass),
                      rigid_mass=self.beam_mass + self.tip_mass)

    def modal(self, damping_ratio, base_excited, electrical=None):
        return modal(self.beam_mass, self.omega1, damping_ratio, base_excited=base_excited,
                     electrical=electrical, tip_mass=self.tip_mass)


def driving_beam(kind: str, *, damping_ratio: float, base_excited: bool = True,
                 mass: float | None = None, stiffness: float | None = None,
                 geometry: BeamGeometry | None = None, tip_mass: float = 0.0,
                 base_correction: bool = True) -> StructuralModel:
    """Driving beam from ``geometry`` or from lumped ``mass`` m_eq (kg, tip mass included) and
    ``stiffness`` (N/m), with a tip mass (kg). ``base_correction``: the lumped model's base
    forcing carries Erturk and Inman's correction (False: a point mass on a spring)."""
    check_kind(kind)
    beam = Cantilever.of(geometry, tip_mass, mass, stiffness)
    if kind == EULER_BERNOULLI:
        return beam.modal(damping_ratio, base_excited)
    return beam.lumped(damping_ratio, base_excited, base_correction)


def piezo_bimorph(kind: str, *, damping_ratio: float, resistance: float,
                  base_excited: bool = False, backward_coupling: bool = True,
                  mass: float | None = None, stiffness: float | None = None,
                  coupling: float | None = None, capacitance: float | None = None,
                  geometry: BimorphGeometry | None = None, tip_mass: float = 0.0,
                  base_correction: bool = True) -> StructuralModel:
    """Piezo bimorph with load ``resistance`` (ohm) and a tip mass (kg).

    Either ``geometry`` or lumped values: ``mass`` m_eq (kg, tip mass included),
    ``stiffness`` (N/m), ``coupling`` theta (N/V, for the tip coordinate) and
    ``capacitance`` (F). For the modal model a lumped theta is mapped to the mode through
    the tip slopes of the two shapes: theta_modal = theta * Phi'(L) / psi'(L),
    psi'(L) = 3 / (2 L); L cancels.
    """
    check_kind(kind)
    beam = Cantilever.of(geometry, tip_mass, mass, stiffness)
    if geometry is not None:
        cp = geometry.capacitance
        slope = (beam.mode.tip_slope if kind == EULER_BERNOULLI
                 else STATIC_SHAPE_TIP_SLOPE / geometry.length)
        theta = geometry.coupling(slope)
    else:
        theta, cp = checks.finite("coupling", coupling), capacitance
        if kind == EULER_BERNOULLI:
            theta *= beam.mode.tip_slope / STATIC_SHAPE_TIP_SLOPE
    electrical = Electrical(theta, cp, resistance, bool(backward_coupling))
    if kind == EULER_BERNOULLI:
        return beam.modal(damping_ratio, base_excited, electrical)
    return beam.lumped(damping_ratio, base_excited, base_correction, electrical)
