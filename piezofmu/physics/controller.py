"""Kinematics of the impact controller: rack-pinion plus in-line slider crank (Section 3.3).

The rack moves with the base, zb, and turns the pinion (radius r_p) and the crank fixed to
it: phi = phi_0 + zb / r_p. The slider of a crank (radius r), rod (length l) and offset e
sits at s(phi) = r cos(phi) + sqrt(l^2 - (r sin(phi) - e)^2). A lever of gain G moves the
piezo beam along its length: x = G (s(phi) - s(phi_0)). The tips overlap, and contact is
possible, while x >= x_engage.

With the defaults (crank to rod 1:1, phi_0 = -pi/2 and a swing of +-pi/2 at the design
amplitude) the slider dwells at s = 0 while zb < 0 and rises to its top dead centre at
zb = +Q, so the tips overlap once per cycle, around the base's upper turning point, where a
driving beam near resonance (lagging the base by about 90 degrees) moves fastest.
"""
from dataclasses import dataclass, field
import math

from . import checks


@dataclass(frozen=True)
class SliderCrank:
    """Parameters in SI units (m, rad, -)."""

    pinion_radius: float = 2.0e-3 / (math.pi / 2)   #: r_p; zb = 2 mm turns the crank by pi/2
    crank_radius: float = 1.0e-3                     #: r
    rod_length: float = 1.0e-3                       #: l (1:1 with the crank, Section 3.3)
    crank_offset: float = 0.0                        #: e, slider line offset
    crank_angle_at_rest: float = -math.pi / 2        #: phi_0, crank angle at zb = 0
    lever_gain: float = 2.0                          #: G, lever amplification
    engage_offset: float = 3.0e-3                    #: x_engage: overlap starts here
    rest_slider: float = field(init=False, repr=False)   #: s(phi_0) (m), kept

    def __post_init__(self):
        checks.positive("pinion_radius", self.pinion_radius)
        checks.positive("crank_radius", self.crank_radius)
        checks.positive("rod_length", self.rod_length)
        checks.finite("crank_offset", self.crank_offset)
        checks.finite("crank_angle_at_rest", self.crank_angle_at_rest)
        checks.positive("lever_gain", self.lever_gain)
        checks.finite("engage_offset", self.engage_offset)
        reach = self.crank_radius + abs(self.crank_offset)
        if self.rod_length < reach:
            raise ValueError(
                "rod_length must be >= crank_radius + |crank_offset| = "
                f"{reach!r} m so that the slider crank closes at every crank angle, "
                f"got {self.rod_length!r}")
        object.__setattr__(self, "rest_slider", self.slider(self.crank_angle_at_rest))

    def crank_angle(self, zb: float) -> float:
        """phi (rad) for base displacement zb (m)."""
        return self.crank_angle_at_rest + zb / self.pinion_radius

    def slider(self, phi: float) -> float:
        """Slider position s(phi) (m) along the line of stroke."""
        r, e = self.crank_radius, self.crank_offset
        # max(): l = r + |e| closes exactly at the toggle point; clip rounding below zero.
        return r * math.cos(phi) + math.sqrt(max(self.rod_length**2 - (r * math.sin(phi) - e)**2,
                                                 0.0))

    def offset(self, zb: float) -> float:
        """Longitudinal offset x (m) of the piezo beam for base displacement zb (m)."""
        return self.lever_gain * (self.slider(self.crank_angle(zb)) - self.rest_slider)

    def overlaps(self, x: float) -> bool:
        """True when the offset x (m) makes the tips overlap, x >= x_engage."""
        return x >= self.engage_offset

    def engaged(self, zb: float) -> bool:
        """True while the tips overlap at base displacement zb (m)."""
        return self.overlaps(self.offset(zb))
