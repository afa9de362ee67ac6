"""Sticking at the master level: the tips move together under the contact force that
keeps the gap closed, until that force falls to zero (``StickingSteps``, mixed into
``master.Master``; docs/design.md "Contact rules").

Every FMU of the contact interface is linear and time-invariant in its held tip force, so
the gap at the end of a step is affine in it: trial steps give the force exactly, and the
release is located by a quadratic fit of the held forces over h, h/2 and h/4.
"""
import math

import numpy as np

from .contact import restitution_impulse

_RELEASE_TOLERANCE = 1e-8     # s: a predicted release this close is taken
_RELEASE_PROBE = 1e-7         # s: step over which the force at a release is checked
_FIT_MIN_STEP = 1e-6          # s: below this the force's sign is read directly, not fitted


class StickingSteps:
    """The master's steps while stuck. Uses the master's ``_save``/``_go``/``_free``,
    ``gap``, ``gate``, ``lower``/``upper``, ``_apply``, ``_release`` and ``_on_switch``."""

    def _stick_force(self, saved, t0, h) -> float:
        """Force held over [t0, t0+h] that closes the gap at t0+h.

        g(t0 + h) is affine in the held force: g_free + F dg/dF. For FMUs that are linear
        and time-invariant in the force (the contact interface's premise) dg/dF depends on
        h alone, so it is measured once per step length by a second trial step and kept.
        """
        self._go(saved, t0, h, 0.0)
        g_free = self.gap()
        slope = self._gap_per_force.get(h)
        if slope is None:
            probe = 1.0
            self._go(saved, t0, h, probe)
            slope = self._gap_per_force[h] = (self.gap() - g_free) / probe
            if len(self._gap_per_force) > 256:
                self._gap_per_force.clear()
        return -g_free / slope

    def _stick_step(self, h: float):
        """One step stuck together, or up to the release where the contact force ends.

        The held force that closes the gap over a step of length h is a weighted mean of
        the instantaneous force, int_0^h 2 (h - s) lambda(s) ds / h^2. With lambda(s) =
        a + b s + c s^2 that is a + b h/3 + c h^2/6; the held forces for h, h/2 and h/4 give
        a, b, c, hence where lambda crosses zero (error O(h^3)).
        """
        t0, saved = self.time, self._save()
        if self.gate is not None:
            self._go(saved, t0, h)
            if not self._engaged():
                switch = self._locate_switch(saved, t0, h, True)
                force = max(self._stick_force(saved, t0, switch - t0), 0.0)
                self._go(saved, t0, switch - t0, force)
                self._free(saved)
                self.force = force
                return self._on_switch(False)
        h = min(h, self._stick_limit)
        if h <= _FIT_MIN_STEP:
            # close to a release: the sign of the force held over this short step decides
            force = self._stick_force(saved, t0, h)
            if force <= 0.0:
                self._go(saved, t0, 0.0)
                self._free(saved)
                return self._release("contact force reached zero")
            self._stick_limit = 2.0 * h        # still pressing: lengthen the steps again
            self._go(saved, t0, h, force)
            self._free(saved)
            self.force = force
            return self._equalise_velocities()
        lengths = (h, 0.5 * h, 0.25 * h)
        held = [self._stick_force(saved, t0, length) for length in lengths]
        a, b, c = np.linalg.solve([[1.0, L / 3.0, L * L / 6.0] for L in lengths], held)
        release = self._first_zero(a, b, c, h)
        if release is None and held[0] < 0.0:
            release = 0.0
        if release is not None:
            self.stats.root_iterations += 1
            # home in: stay stuck for most of the way, then look again on a shorter step
            self._stick_limit = max(0.4 * release, _RELEASE_PROBE)
            if release <= _RELEASE_TOLERANCE:
                self._go(saved, t0, 0.0)
                self._free(saved)
                return self._stick_step(self._stick_limit)
            h = 0.8 * release
            held = [self._stick_force(saved, t0, h)]
        else:
            self._stick_limit = math.inf
        self._go(saved, t0, h, held[0])
        self._free(saved)
        self.force = held[0]
        self._equalise_velocities()

    def _still_pressing(self) -> bool:
        """Is the force that holds the tips together over a very short step positive?"""
        t1, probe = self.time, self._save()
        force = self._stick_force(probe, t1, _RELEASE_PROBE)
        self._go(probe, t1, 0.0)
        self._free(probe)
        return force > 0.0

    @staticmethod
    def _first_zero(a: float, b: float, c: float, h: float):
        """First s in [0, h] where a + b s + c s^2 falls through zero, or None."""
        if a <= 0.0:
            return 0.0
        roots = np.roots([c, b, a]) if c != 0.0 else (np.array([-a / b]) if b else [])
        real = sorted(r.real for r in np.atleast_1d(roots) if abs(r.imag) < 1e-12 * h
                      and 0.0 <= r.real <= h)
        return real[0] if real else None

    def _equalise_velocities(self):
        """Plastic correction of the O(h^2) velocity drift of a held force."""
        vd, md = self.lower.get("zdot", "m_eff")
        vp, mp = self.upper.get("zdot", "m_eff")
        self._apply(restitution_impulse(vd, vp, md, mp, 0.0), md, mp)
