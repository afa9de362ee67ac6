"""Event prediction from output derivatives: the gap's Taylor series at a step's start.

FMUs that declare ``maxOutputDerivativeOrder`` >= ``MIN_ORDER`` give z', ..., z^(N) of both
tips (fmi2GetRealOutputDerivatives), so the master knows the gap's Taylor coefficients
c_k = g^(k)(t0) / k! exactly at the step's start. With a bound B on |g^(N)| over the step,

    g(t0 + s) >= L(s) = sum_{k<N} c_k s^k - B s^N / N!     (Lagrange remainder),

so the gap stays open while L > 0, and L's first zero is a time the master can step to
without passing the contact. From there the next zero of L is a few orders of magnitude
closer to the contact (the remainder shrinks as s^N): two or three such steps reach it to
rounding, with no rollback. B is an estimate, as the master knows nothing of the FMUs'
equations: the largest |g^(N)| seen (at step starts, and g^(N)(xi) inside each predicted
step, from its end: g(s) - P_{N-1}(s) = g^(N)(xi) s^N / N!), times a margin; a step whose
end shows a larger g^(N) broke the bound and is taken again by the search.

``PredictedSteps`` are the master's steps built on this (mixed into ``master.Master``):
near a contact only, where the search's bound on |g''| cannot keep the step clear; the
step after an impact is a short separation step, so that the next one starts with
derivatives of the motion after it. FMUs without the derivatives keep the search.
"""
import math

import numpy as np

MIN_ORDER = 3       # g, g', g'', g''': the least that makes the bound useful
MAX_ORDER = 7       # what the beam FMUs give; more costs reads for little gain
MARGIN = 2.0        # B = MARGIN * the largest |g^(N)| seen
_WALK_ROUNDS = 4    # expansions of L on the way to its first zero before its roots decide
_ROUNDING_GAP = 1e-15  # m: a predicted gap this close to the actual one is rounding
_WINDOW_STEPS = 4   # a series read is looked ahead over this many steps
_MIN_STEP = 1e-9    # s: separation steps shorter than this are left to the search


def _shifted(a, d: float) -> list:
    """Coefficients of p(d + u) in u from those of p(s) (repeated synthetic division)."""
    e = list(a)
    n = len(e) - 1
    for i in range(n):
        for k in range(n - 1, i - 1, -1):
            e[k] += d * e[k + 1]
    return e


def _concave_zero(e, span: float):
    """A point in (0, span] at or below the first zero of the concave minorant
    f(u) = e0 + e1 u - u T(u), T(u) = sum_{j>=2} |e_j| u^(j-1) (increasing), or None when
    f stays positive on [0, span] (e0 > 0). u <- e0 / (T(u) - e1) from a point past the
    zero lands at or below it (T is then an overestimate) and from there at or above it:
    the better of the two safe iterates is returned."""
    e0, e1, rest = e[0], e[1], [abs(x) for x in e[2:]]

    def grow(u):
        value = 0.0
        for x in reversed(rest):
            value = value * u + x
        return value * u

    if not e0 > 0.0:
        return 0.0
    if e0 + e1 * span - span * grow(span) > 0.0:
        return None
    past = span if e1 >= 0.0 else min(span, e0 / -e1)   # f(past) <= 0
    safe = e0 / (grow(past) - e1)
    beyond = grow(safe) - e1
    if beyond > 0.0:
        safe = max(safe, e0 / (grow(e0 / beyond) - e1))
    return safe


def order_of(*instances) -> int:
    """The derivative order a master can use with these FMUs (0: none, use the search)."""
    order = min(instance.max_output_derivative_order for instance in instances)
    return min(order, MAX_ORDER) if order >= MIN_ORDER else 0


class GapSeries:
    """The signed gap's Taylor coefficients c_k = g^(k) / k! at a point (``of_tips``:
    from g (m) and g' (m/s) there and [z', ..., z^(N)] of the lower and upper tip (m/s^k);
    ``sign``: +1, or -1 where the approach is downward, the master's signed gap)."""

    def __init__(self, coefficients):
        self.c = list(coefficients)                    # c_0 .. c_N (m/s^k)
        self.order = n = len(self.c) - 1
        self.factorial = math.factorial(n)
        self.top = abs(self.c[n]) * self.factorial     # |g^(N)| at the point

    @classmethod
    def of_tips(cls, gap: float, rate: float, lower, upper, sign: float = 1.0):
        return cls([gap, rate] + [sign * (u - l) / math.factorial(k)
                                  for k, (l, u) in enumerate(zip(lower[1:], upper[1:]), 2)])

    def lower(self, s: float, bound: float) -> float:
        """L(s) = P_{N-1}(s) - bound s^N / N! <= g(t0 + s) while |g^(N)| <= bound."""
        c, value = self.c, 0.0
        for k in range(self.order - 1, -1, -1):
            value = value * s + c[k]
        return value - bound * s ** self.order / self.factorial

    def clear_by_norm(self, h: float, bound: float, tolerance: float) -> bool:
        """Cheap sufficient test that L > tolerance on [0, h]: g + g' s minus every other
        term at its largest is concave, so it is enough that it holds at both ends."""
        c = self.c
        worst = sum(abs(c[k]) * h ** k for k in range(2, self.order))
        return c[0] > tolerance and \
            c[0] + c[1] * h - worst - bound * h ** self.order / self.factorial > tolerance

    def first_zero(self, h: float, bound: float):
        """The first s in (0, h] where L falls to zero (L >= 0 on [0, s] up to rounding),
        or None when L stays positive: by ``_walk`` where it settles in a few rounds (an
        approach), else from the polynomial's roots."""
        settled, s = self._walk(h, bound)
        return s if settled else self._root_zero(h, bound)

    def _walk(self, h: float, bound: float):
        """(settled, s): L expanded about the point reached, d (a polynomial shift), and
        stepped to the zero of its concave minorant e0 + e1 u - sum_{j>=2} |e_j| u^j,
        which cannot pass a zero of L; near L's zero that is Newton's step with an O(u^2)
        shortfall, so it settles in two or three rounds. Not settled (L held up by terms
        the minorant counts against it): ``_root_zero`` decides."""
        a = self.c[:self.order] + [-bound / self.factorial]    # L's coefficients at 0
        d = 0.0
        for _ in range(_WALK_ROUNDS):
            u = _concave_zero(_shifted(a, d) if d else a, h - d)
            if u is None:
                return d == 0.0, None     # after a round, L may still dip: not settled
            if u <= 1e-12 * (d + u):
                return True, d + u
            d += u
        return False, d

    def _root_zero(self, h: float, bound: float):
        """First zero of L in (0, h] from the roots of the polynomial (``np.roots``: the
        companion matrix's eigenvalues); roots with a small imaginary part count as real
        (a near touch is stopped at, not stepped over)."""
        n = self.order
        # in u = s / h (coefficients of comparable size), highest power first
        scaled = [-bound * h ** n / self.factorial] + [self.c[k] * h ** k
                                                      for k in range(n - 1, -1, -1)]
        roots = np.roots(scaled)
        candidates = [r.real for r in roots.tolist()
                      if 0.0 < r.real <= 1.0 and abs(r.imag) <= 1e-6 * abs(r)]
        if not candidates:
            return None
        s = h * min(candidates)
        # the eigenvalues are accurate to the companion matrix's rounding: stay on L >= 0
        for _ in range(8):
            if self.lower(s, bound) >= 0.0:
                break
            s *= 1.0 - 1e-12
        return s

    def remainder_sample(self, s: float, gap_end: float, noise: float) -> float:
        """|g^(N)(xi)| for some xi in (0, s), from the gap at the step's end; 0 when the
        remainder is within ``noise`` (m, the gap's rounding: over a short step the
        quotient would be rounding over s^N)."""
        remainder = abs(gap_end - self.lower(s, 0.0))
        return remainder * self.factorial / s ** self.order if remainder > noise else 0.0


class PredictedSteps:
    """The master's steps near a contact from the gap's series (mixed into ``Master``,
    whose state and helpers they use: ``_signed``, ``_advance``, the anchor)."""

    def _predicted_step(self, h: float) -> bool:
        """A step chosen from the gap's Taylor series (``prediction``): True when taken.

        Only near a contact (where ``_clear_by_bound`` fails) and with FMUs that give the
        derivatives. The series read at a step's start keeps the gap open up to the first
        zero of its lower bound L: while the FMUs fly free from there with the same inputs
        (``_window``), later steps inside that time need no new read. A step ends where L
        keeps the gap open, else at L's first zero, short of the contact; at the contact
        (the Newton distance -g/g' within a thousandth of the event tolerance) the impact
        is applied and the short separation step after it taken (``_separation_step``; if
        it cannot be, the search takes it). Like a clear step it shares
        the anchor's saved state: if its end shows the gap crossed or a larger |g^(N)| than
        the bound, it is re-run from the anchor and False lets the search take it.
        """
        if not self._order or self.gate is not None \
                or (self.s.mode == "pluck" and not self.armed) or not self._contact_enabled():
            return False
        if self._pending_rate is not None:
            return self._separation_step(h)
        g0, r0 = self._signed()
        if self._clear_by_bound(g0, r0, h):
            return False                 # far from contact: a clear step, no derivatives
        polish = self._polish()
        if r0 < 0.0 and g0 <= -polish * r0:
            self._impact()               # at the contact (to rounding), closing
            if self.stuck or self._pending_rate is None:
                return True              # stuck or grazing: the next step says how on
            return self._separation_step(h)
        if not g0 > 0.0:
            return False
        t0 = self.time
        window = self._window
        # a contact in sight over h (g + g' h < 0): else only a series keeping the whole
        # step open helps, and the search takes a step shorter than h
        approach = r0 < 0.0 and -g0 < h * -r0
        if window is None or not window[0] <= t0 or t0 + h > window[1]:
            if not approach and self._series_falls_short(g0, r0, h):
                return False             # a read would not help: the search decides
            window = self._read_window(g0, r0, h)
            if window is None:
                return False             # not finite: the search, then the guards, say so
        start, until, series = window
        bound = MARGIN * self.derivative_bound
        length = min(h, until - t0)
        if not t0 < t0 + length or (length < h and not approach):
            return False                 # a bound too loose to help: the search decides
        steps = self._anchored()
        self._advance(length)
        g1, r1 = self._signed()
        sample = series.remainder_sample(self.time - start, g1, _ROUNDING_GAP)
        self.derivative_bound = max(self.derivative_bound, sample)
        if sample > bound or (g1 < 0.0 and not (r1 < 0.0 and -g1 <= -polish * r1)):
            self._replay(t0)             # the bound did not hold: the search takes the step
            return False
        self._window = window if length < until - t0 and self._free_inputs else None
        self.accel_bound = max(self.accel_bound, abs(r1 - r0) / length)
        return self._keep(steps, t0, length)

    def _series_falls_short(self, g0: float, r0: float, h: float) -> bool:
        """Would a series read at a step's start surely not keep the gap open over h?
        L(h) = g(h) - (its remainder) - B h^N / N!, the remainder at most B h^N / N! / MARGIN:
        L(h) < 0 where the rest of the bound outgrows g + |g'| h + a h^2 / 2, at least the
        largest g(h) the search's bound a on |g''| allows (step lengths over which the tips' fastest motion turns more than
        about a radian, like model I's bimorph at 10 ms). Saves the derivative reads and
        L's roots of steps the search takes anyway; an estimate, like both bounds: it only
        decides which of two exact ways takes the step."""
        n = self._order
        rest = (MARGIN - 1.0) * self.derivative_bound * h ** n / math.factorial(n)
        return rest > g0 + abs(r0) * h + 0.5 * self._curvature() * h * h

    def _separation_step(self, h: float) -> bool:
        """The step after an impact, while its impulses wait for the next doStep (the
        derivatives do not show them yet): only as long as the search's bound keeps the
        opening gap open, g >= g' t - a t^2 / 2 up to its peak t = g' / a, so that the next
        step starts with derivatives of the motion after the impact. Its own saved state
        (the impulses are set after any anchor): if the search would look inside it, it is
        rolled back and False lets the search take it."""
        g0, r0 = self._signed()
        length = min(h, r0 / self._curvature()) if r0 > 0.0 else 0.0
        if length < _MIN_STEP:
            return False
        t0 = self.time
        self._drop_anchor()
        steps = self._anchored()
        self._advance(length)
        g1, r1 = self._signed()
        self.accel_bound = max(self.accel_bound, abs(r1 - r0) / length)
        if g1 <= 0.0 or self._dip_possible(g0, r0, g1, r1, length):
            self._replay(t0)
            return False
        return self._keep(steps, t0, length)

    def _keep(self, steps: list, t0: float, h: float) -> bool:
        """A predicted step from t0 without a saved state of its own: its anchor's
        ``steps`` list it for a replay."""
        steps.append((t0, h))
        self.stats.predicted_steps += 1
        self._after_free_step()
        return True

    def _read_window(self, g0: float, r0: float, h: float):
        """(start, end, series): the gap's series now and the time up to which its lower
        bound keeps the gap open (looked for over ``_WINDOW_STEPS`` steps of length h);
        None if a derivative is not finite."""
        series = GapSeries.of_tips(
            g0, r0, self.lower.output_derivatives("z", self._order),
            self.upper.output_derivatives("z", self._order), self._direction())
        if not math.isfinite(sum(series.c)):
            return None
        self.derivative_bound = max(self.derivative_bound, series.top)
        bound = MARGIN * self.derivative_bound
        horizon = h * (_WINDOW_STEPS if self._free_inputs else 1)
        clear = horizon if series.clear_by_norm(horizon, bound, 0.0) else \
            (series.first_zero(horizon, bound) or horizon)
        self._window = (self.time, self.time + clear, series)
        return self._window
