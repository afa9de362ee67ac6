"""Sticking at the master level: the tips move together under the contact force that
keeps the gap closed, until that force falls to zero (``StickingSteps``, mixed into
``master.Master``; docs/design.md "Contact rules").

Every FMU of the contact interface is linear and time-invariant in its held tip force, so
the gap at the end of a step is affine in it: trial steps give the force exactly. A
quadratic fit of the held forces over h, h/2 and h/4 tells about where the contact force
falls to zero; close to there, the Taylor series of the free gap and of the gap's response
to a held force give the contact force of the exact stuck motion, and its zero is the
release.
"""
import math

import numpy as np

from .contact import restitution_impulse

_RELEASE_PROBE = 1e-7         # s: shortest step a held force is measured over
_LOCATE_WITHIN = 1e-4         # s: a release guessed this close is located exactly
_NODES = 4                    # trial lengths of that location (lambda of degree _NODES - 1)


class StickingSteps:
    """The master's steps while stuck. Uses the master's ``_save``/``_go``/``_free``,
    ``gap``, ``gate``, ``lower``/``upper``, ``_apply``, ``_release``, ``_on_switch`` and
    ``grazed``."""

    def _gap_response(self, saved, t0, h) -> tuple[float, float]:
        """(g_free, dg/dF): the gap at t0+h with no force held over [t0, t0+h], and its
        change per newton of a force held over it.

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
        return g_free, slope

    def _stick_force(self, saved, t0, h) -> float:
        """Force (N) held over [t0, t0+h] that closes the gap at t0+h."""
        g_free, slope = self._gap_response(saved, t0, h)
        return -g_free / slope

    def _stick_step(self, h: float):
        """One step stuck together, or up to the release where the contact force ends.

        The held force that closes the gap over a step of length h is a weighted mean of
        the instantaneous force, int_0^h 2 (h - s) lambda(s) ds / h^2 to leading order.
        With lambda(s) = a + b s + c s^2 that is a + b h/3 + c h^2/6; the held forces for
        h, h/2 and h/4 give a, b, c, hence about where lambda crosses zero. Within
        ``_LOCATE_WITHIN`` of the step's start that guess is replaced by the exact zero
        (``_release_time``); farther away the tips stay stuck for most of the way and
        look again from there.
        """
        t0, saved = self.time, self._save()
        start = self._signed()      # (g, g') at t0, which the stuck motion keeps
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
        lengths = (h, 0.5 * h, 0.25 * h)
        held = [self._stick_force(saved, t0, length) for length in lengths]
        a, b, c = np.linalg.solve([[1.0, L / 3.0, L * L / 6.0] for L in lengths], held)
        release = self._first_zero(a, b, c, h)
        if release is None and held[0] < 0.0:
            release = 0.0
        if release is not None:
            self.stats.root_iterations += 1
            guess = max(release, 0.25 * h)  # one near t0 is searched for over [0, h/2]
            if release <= _LOCATE_WITHIN:
                at = self._release_time(saved, t0, start, guess)
                if at is not None:
                    if at > self.s.event_tolerance:
                        # below the probe the gap's response to a force is at rounding
                        # level: the force held over the probe is as close to lambda
                        self.force = self._stick_force(saved, t0, max(at, _RELEASE_PROBE))
                        self._go(saved, t0, at, self.force)
                        self._equalise_velocities()
                    else:
                        self._go(saved, t0, 0.0)
                    self._free(saved)
                    # the tips part with g = g' = g'' = 0: whether they touch again at
                    # rounding level right after is chance, and no contact (as for the
                    # exact reference, whose free flight starts from grazing there)
                    self.grazed = True
                    return self._release("contact force reached zero")
            # home in: stay stuck for most of the way, then look again on a shorter step
            # (to the predicted release: a step past it would hold the tips together
            # after the contact force has turned negative)
            ahead = guess if release <= _LOCATE_WITHIN else release
            self._stick_limit = 0.4 * ahead
            h = 0.8 * ahead
            held = [self._stick_force(saved, t0, h)]
        else:
            self._stick_limit = math.inf
        self._go(saved, t0, h, held[0])
        self._free(saved)
        self.force = held[0]
        self._equalise_velocities()

    def _release_time(self, saved, t0, start, guess: float):
        """s in [0, 2 guess] at which the contact force of the exact stuck motion from the
        saved state (taken at t0, where (g, g') was ``start``) falls to zero, or None if it
        does not there.

        That force lambda keeps g at g(t0) + g'(t0) s: with P(s) the closing the free gap
        needs, g(t0) + g'(t0) s - g_free(s), and G(s) = dg/dF of a force held over s,
        P = K * lambda (a convolution) with K = G' (the FMUs are linear and time-invariant
        in the force; G(0) = G'(0) = 0). P and G at ``_NODES`` lengths across the span give
        their Taylor series from s^2 on, and the Laplace transforms (P^ = z G^ lambda^) the
        series of lambda: P_K = sum_k G_k lambda_(K-k), in derivatives at t0.
        """
        (g0, r0), span, n = start, 2.0 * guess, _NODES
        nodes = [span * (i + 1) / n for i in range(n)]
        closing, response = [], []
        for s in nodes:
            g_free, slope = self._gap_response(saved, t0, s)
            closing.append(g0 + r0 * s - g_free)
            response.append(slope)
        # in x = s / span: P = sum_k p_k x^k, G = sum_k q_k x^k, lambda = sum_m l_m x^m
        powers = [[((i + 1) / n) ** k for k in range(2, n + 2)] for i in range(n)]
        p = np.linalg.solve(powers, closing)
        q = np.linalg.solve(powers, response)
        lam = []
        for m in range(n):          # K = m + 2: p_K = sum_k q_k l_(K-k) / C(K, k)
            big = m + 2
            rest = sum(q[k - 2] * lam[big - k] / math.comb(big, k) for k in range(3, big + 1))
            lam.append((p[m] - rest) * math.comb(big, 2) / q[0])
        if lam[0] <= 0.0:
            return 0.0
        roots = np.roots(lam[::-1])
        real = sorted(r.real for r in roots if abs(r.imag) < 1e-9 and 0.0 < r.real <= 1.0)
        return real[0] * span if real else None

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
