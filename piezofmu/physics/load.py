"""The resistive load of a base-excited harvester in harmonic steady state: power against R,
and the optimal load in closed form (the fair baseline for any claim about a load).

For the single-coordinate model of ``model.py`` under zb = Q sin(Omega t) (tip force 0):

    (k_q - m_q W^2 + j W c_q) q + theta_m v = I_q W^2 Q,    (j W C_p + 1/R) v = j W theta q.

With Z = a + j b = k_q - m_q W^2 + j W c_q, the voltage is v = j W theta R F / D,
D = Z (1 + j W R C_p) + j W R theta theta_m, F = I_q W^2 Q, and

    |D|^2 = A0 + A1 R + A2 R^2,   A0 = a^2 + b^2,   A1 = 2 W b theta theta_m,
    A2 = W^2 (b^2 C_p^2 + (a C_p + theta theta_m)^2),

so the average power P(R) = W^2 theta^2 F^2 R / (2 |D|^2) is largest at
R_opt = sqrt(A0 / A2), where P = W^2 theta^2 F^2 / (2 (2 sqrt(A0 A2) + A1)). Without
coupling back (theta_m = 0, or far from resonance) R_opt = 1 / (W C_p).
"""
from dataclasses import dataclass
import math

from . import checks
from .model import StructuralModel


@dataclass(frozen=True)
class HarmonicLoad:
    """Steady harmonic response of ``model`` (with electrics) to base motion Q at W (rad/s)."""

    model: StructuralModel
    omega: float       #: W (rad/s)
    amplitude: float   #: Q (m)

    def __post_init__(self):
        if self.model.electrical is None:
            raise ValueError("the model has no electrical load")
        checks.positive("omega", self.omega)
        checks.non_negative("base amplitude", self.amplitude)

    def _terms(self):
        m, el, w = self.model, self.model.electrical, self.omega
        a, b = m.stiffness_q - m.mass_q * w**2, w * m.damping_q
        tt = el.theta**2 if el.backward_coupling else 0.0
        a2 = w**2 * ((b * el.capacitance)**2 + (a * el.capacitance + tt)**2)
        force = m.base_inertia * w**2 * self.amplitude
        return a * a + b * b, 2 * w * b * tt, a2, (w * el.theta * force)**2

    def power(self, resistance: float) -> float:
        """Average harvested power (W) on ``resistance`` (ohm)."""
        r = checks.positive("resistance", resistance)
        a0, a1, a2, num = self._terms()
        return num * r / (2 * (a0 + a1 * r + a2 * r * r))

    def voltage_amplitude(self, resistance: float) -> float:
        """Amplitude of the load voltage (V) on ``resistance`` (ohm)."""
        return math.sqrt(2 * resistance * self.power(resistance))

    @property
    def optimal_resistance(self) -> float:
        """R_opt = sqrt(A0 / A2) (ohm)."""
        a0, _, a2, _ = self._terms()
        return math.sqrt(a0 / a2)

    @property
    def optimal_power(self) -> float:
        """P(R_opt) = W^2 theta^2 F^2 / (2 (2 sqrt(A0 A2) + A1)) (W)."""
        a0, a1, a2, num = self._terms()
        return num / (2 * (2 * math.sqrt(a0 * a2) + a1))
