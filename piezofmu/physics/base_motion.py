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


class SineBase:
    """zb = Q sin(2 pi f t): amplitude Q (m), frequency f (Hz); the one home of the sine
    base motion (the BaseExcitation FMU's ``excitation.SineMotion`` is this class)."""

    size = 2
    external = False
    _NAMES = ("base_amplitude", "base_frequency")     # the parameters, for messages

    def __init__(self, amplitude: float, frequency: float):
        self.amplitude = checks.non_negative(self._NAMES[0], amplitude)
        self.omega = 2.0 * math.pi * checks.non_negative(self._NAMES[1], frequency)
        self._sine = (None, 0.0, 1.0)      # (t, sin(Omega t), cos(Omega t)) last asked

    def block(self) -> np.ndarray:
        w = self.omega
        return np.array([[0.0, w], [-w, 0.0]])

    def rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(displacement, velocity, acceleration) rows over [s, c]."""
        w = self.omega
        return np.array([1.0, 0.0]), np.array([0.0, w]), np.array([-w * w, 0.0])

    def _at(self, time: float) -> tuple:
        """(t, sin(Omega t), cos(Omega t)), kept for the last t: a step ends where the next
        begins, so its outputs and the next step's generator share one evaluation."""
        sine = self._sine
        if sine[0] != time:
            wt = self.omega * time
            sine = self._sine = (time, math.sin(wt), math.cos(wt))
        return sine

    def write_generator(self, y: np.ndarray, offset: int, time: float):
        """Write [s, c] at ``time`` into y[offset:] (the beam's augmented state)."""
        _, s, c = self._at(time)
        q = self.amplitude
        y[offset] = q * s
        y[offset + 1] = q * c

    def motion(self, time: float) -> tuple[float, float]:
        """(zb (m), zb' (m/s)) at ``time`` (s)."""
        _, s, c = self._at(time)
        q = self.amplitude
        return q * s, q * self.omega * c

    def terms(self) -> tuple:
        """(``write_generator``'s two values, ``motion``'s two) as terms (op, i, j, c) of
        ``terms.py`` over [sin, cos](Omega t): the same operations, for the status shim's
        armed step, which evaluates them at the master's time with the libm sin and cos
        that ``math`` calls (fmi/beam_slave.py)."""
        q = self.amplitude
        return ((0, 0, 0, q), (0, 1, 0, q)), ((0, 0, 0, q), (0, 1, 0, q * self.omega))

    def at(self, t: float) -> tuple[float, float, float, float]:
        """(z, zdot, a, a') at t (the interface of ``excitation``'s motions)."""
        _, s, c = self._at(t)
        q, w = self.amplitude, self.omega
        return q * s, q * w * c, -q * w * w * s, -q * w**3 * c

    def next_breakpoint(self, t: float) -> float:
        return math.inf

    def frequency(self, t: float) -> float:
        return self.omega / (2.0 * math.pi)

    def start(self, time: float):
        """Nothing to set: the sine is a function of time."""

    def advance(self, y: np.ndarray, offset: int = 0):
        """Nothing to keep: the sine is a function of time."""

    def snapshot(self):
        return None

    def restore(self, snapshot):
        pass

    def state_of(self, snapshot) -> dict:
        return {}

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

    def write_generator(self, y: np.ndarray, offset: int, time: float):
        """Write [zb, zb', a, a'] of the current input into y[offset:] (the beam's
        augmented state)."""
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
        """Advance the base alone by h (s), exactly: zb and zb' of the cubic (``cubic``)."""
        self.z, self.zdot = cubic(self.z, self.zdot, self.acceleration, self.slope, h)[:2]

    def snapshot(self) -> tuple:
        return self.z, self.zdot, self.acceleration, self.slope

    def restore(self, snapshot: tuple):
        self.z, self.zdot, self.acceleration, self.slope = snapshot

    @staticmethod
    def state_of(snapshot: tuple) -> dict:
        return dict(zip(("z", "zdot", "acceleration", "slope"), map(float, snapshot)))

    def get_state(self) -> dict:
        return self.state_of(self.snapshot())

    def set_state(self, state: dict):
        self.z, self.zdot = float(state["z"]), float(state["zdot"])
        self.acceleration, self.slope = float(state["acceleration"]), float(state["slope"])


def cubic(z: float, zdot: float, a: float, j: float, tau: float) -> tuple:
    """(z, zdot, a) at tau (s) of a motion with acceleration a + j tau from z (m), zdot
    (m/s), a (m/s^2), j (m/s^3): the exact double integral of a linear acceleration."""
    return (z + tau * (zdot + tau * (a / 2 + j * tau / 6)), zdot + tau * (a + j * tau / 2),
            a + j * tau)
