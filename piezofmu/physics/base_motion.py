"""How a beam's clamp moves: the generator states appended to its exact propagator.

Two generators, each a small autonomous linear system, so that a beam augmented with one
stays y' = M y and is stepped exactly for any step length (``exact.ExactLTI``):

  * ``SineBase``: zb = Q sin(Omega t) from s = Q sin(Omega t), c = Q cos(Omega t),
    s' = Omega c, c' = -Omega s (the internal sine; a function of time, no state of its own).
  * ``ExternalBase``: the base follows an input acceleration a_base (m/s^2) that is a
    polynomial over each step, a(t0 + tau) = a0 + j tau: held (j = 0), or the first-order
    hold of FMI ``fmi2SetRealInputDerivatives`` (j = da/dt). States [zb, zb', a, j] with
    zb'' = a, a' = j, j' = 0: the input polynomial is part of the augmented system, so
    displacement, velocity and the energy integrals stay exact. zb and zb' are integrated
    from the start values z_base_start, zdot_base_start.

Each generator gives rows over its own states for the base displacement, velocity and
acceleration; the beam embeds them (``subsystem.BeamSubsystem``).
"""
import math

import numpy as np

from . import checks
from .exact import ExactLTI


class SineBase:
    """zb = Q sin(2 pi f t): amplitude Q (m), frequency f (Hz)."""

    size = 2
    external = False

    def __init__(self, amplitude: float, frequency: float):
        self.amplitude = checks.non_negative("base_amplitude", amplitude)
        self.omega = 2.0 * math.pi * checks.non_negative("base_frequency", frequency)

    def block(self) -> np.ndarray:
        w = self.omega
        return np.array([[0.0, w], [-w, 0.0]])

    def rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(displacement, velocity, acceleration) rows over [s, c]."""
        w = self.omega
        return np.array([1.0, 0.0]), np.array([0.0, w]), np.array([-w * w, 0.0])

    def generator(self, time: float) -> np.ndarray:
        wt = self.omega * time
        return np.array([self.amplitude * math.sin(wt), self.amplitude * math.cos(wt)])

    def write_generator(self, y: np.ndarray, offset: int, time: float):
        """Write ``generator(time)`` into y[offset:] (the beam's augmented state)."""
        wt = self.omega * time
        y[offset] = self.amplitude * math.sin(wt)
        y[offset + 1] = self.amplitude * math.cos(wt)

    def motion(self, time: float) -> tuple[float, float]:
        """(zb (m), zb' (m/s)) at ``time`` (s)."""
        wt = self.omega * time
        return self.amplitude * math.sin(wt), self.amplitude * self.omega * math.cos(wt)

    def start(self, time: float):
        """Nothing to set: the sine is a function of time."""

    def advance(self, y: np.ndarray, offset: int = 0):
        """Nothing to keep: the sine is a function of time."""

    def get_state(self) -> dict:
        return {}

    def set_state(self, state: dict):
        pass


class ExternalBase:
    """Base driven by an input acceleration, integrated from zb, zb' start values (m, m/s)."""

    size = 4
    external = True
    _BLOCK = np.diag([1.0, 1.0, 1.0], k=1)     # zb' = zbd, zbd' = a, a' = j, j' = 0

    def __init__(self, z_start: float = 0.0, zdot_start: float = 0.0):
        self.z_start = checks.finite("z_base_start", z_start)
        self.zdot_start = checks.finite("zdot_base_start", zdot_start)
        self.z, self.zdot = self.z_start, self.zdot_start
        self.acceleration = 0.0    # a0 (m/s^2) at the start of the next step
        self.slope = 0.0           # j (m/s^3) over the next step
        self._alone = None         # the generator's own propagator (no beam attached)

    def block(self) -> np.ndarray:
        return self._BLOCK.copy()

    def rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(displacement, velocity, acceleration) rows over [zb, zb', a, j]."""
        e = np.eye(4)
        return e[0], e[1], e[2]

    def set_input(self, acceleration: float, slope: float = 0.0):
        """The input over the next step: a(t0 + tau) = acceleration + slope tau."""
        self.acceleration = checks.finite("a_base", acceleration)
        self.slope = checks.finite("derivative of a_base", slope)

    def generator(self, time: float) -> np.ndarray:
        return np.array([self.z, self.zdot, self.acceleration, self.slope])

    def write_generator(self, y: np.ndarray, offset: int, time: float):
        """Write ``generator(time)`` into y[offset:] (the beam's augmented state)."""
        y[offset:offset + 4] = self.z, self.zdot, self.acceleration, self.slope

    def motion(self, time: float) -> tuple[float, float]:
        return self.z, self.zdot

    def start(self, time: float):
        self.z, self.zdot = self.z_start, self.zdot_start

    def advance(self, y: np.ndarray, offset: int = 0):
        """Keep zb, zb' = y[offset], y[offset + 1] from the end of a step (the input stays
        as set)."""
        self.z, self.zdot = y[offset:offset + 2].tolist()

    def step(self, h: float):
        """Advance the base alone by h (s), exactly, with the same block a beam embeds."""
        if self._alone is None:
            self._alone = ExactLTI(self.block(), {})
        y, _ = self._alone.step(self.generator(0.0), h)
        self.advance(y)

    def get_state(self) -> dict:
        return {"z": float(self.z), "zdot": float(self.zdot),
                "acceleration": float(self.acceleration), "slope": float(self.slope)}

    def set_state(self, state: dict):
        self.z, self.zdot = float(state["z"]), float(state["zdot"])
        self.acceleration, self.slope = float(state["acceleration"]), float(state["slope"])
