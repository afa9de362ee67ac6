"""The event search of the master: where the gap g of two FMUs' tips reaches zero inside a
step (``EventSearch``, mixed into ``master.Master``; docs/design.md "Contact").

The FMUs are at the end of a step whose start was saved; a sign change of g brackets a
zero, a touch-and-return inside the step is excluded with the bound |g''| <= a (the
master's ``_curvature``), else the interval is halved and searched again, each point
reached by rolling back to the saved state and stepping there (``_go``). A bracketed
zero is located by safeguarded Newton on g with the exact rate g', from the zero of the
Hermite interpolant of g, g' at both ends and at earlier points of the same free flight
(the master's ``_past``, where they converge), to far inside ``event_tolerance``; switches that decide what
comes next (engagement, a stroke reversal) are bisected to ``switch_tolerance``.
"""
_MIN_SEARCH_INTERVAL = 1e-9   # s: below this a touch-and-return cannot be resolved
_POLISH = 1e-3                # of the event tolerance: a zero is placed this far inside it
_CONVERGING = 0.5             # a first guess from earlier points: each adds this much less


def stays_open(g: float, rate: float, h: float, a: float, floor: float) -> bool:
    """Does the bound g + rate t - a t^2 / 2 on a gap (|g''| <= a) stay above ``floor`` on
    [0, h]? A concave parabola: it is enough that it does at both ends."""
    return g > floor and g + rate * h - 0.5 * a * h * h > floor


def _hermite_zero(lo, glo, rlo, hi, ghi, rhi) -> float:
    """Zero in (lo, hi) of the cubic Hermite interpolant of g, g' (g(lo) > 0 >= g(hi)),
    by bisection-safeguarded Newton on the cubic; the midpoint if the data do not bracket."""
    h = hi - lo
    if not h > 0.0:
        return lo

    def cubic(s):      # value and slope at lo + s h (s in [0, 1]), slopes scaled by h
        s2, s3 = s * s, s * s * s
        value = ((2 * s3 - 3 * s2 + 1) * glo + (s3 - 2 * s2 + s) * h * rlo
                 + (-2 * s3 + 3 * s2) * ghi + (s3 - s2) * h * rhi)
        slope = ((6 * s2 - 6 * s) * glo + (3 * s2 - 4 * s + 1) * h * rlo
                 + (-6 * s2 + 6 * s) * ghi + (3 * s2 - 2 * s) * h * rhi)
        return value, slope
    a, b = 0.0, 1.0
    s = glo / (glo - ghi) if glo > ghi else 0.5
    for _ in range(30):
        value, slope = cubic(s)
        if value > 0.0:
            a = s
        else:
            b = s
        nxt = s - value / slope if slope != 0.0 else 0.5 * (a + b)
        if not a < nxt < b:
            nxt = 0.5 * (a + b)
        if abs(nxt - s) < 1e-15:
            break
        s = nxt
    return lo + s * h


def _newton_form(points):
    """(nodes, coefficients): Newton's form of the Hermite interpolant of g and g' at
    ``points`` ((t, g, g'), distinct times), each time a doubled node (confluent divided
    differences, made in place: one loop, no list per order). The first 2k terms are the
    interpolant of the first k points."""
    nodes = [t for t, _, _ in points for _ in (0, 1)]
    c = [g for _, g, _ in points for _ in (0, 1)]
    n = len(nodes)
    for i in range(n - 1, 0, -1):       # first order: g' at a doubled node
        c[i] = points[i >> 1][2] if i & 1 else (c[i] - c[i - 1]) / (nodes[i] - nodes[i - 1])
    for j in range(2, n):
        for i in range(n - 1, j - 1, -1):
            c[i] = (c[i] - c[i - 1]) / (nodes[i] - nodes[i - j])
    return nodes, c


def _hermite(points):
    """p(t) and p'(t) of the Hermite interpolant of g and g' at ``points`` ((t, g, g'),
    distinct times)."""
    return _horner(*_newton_form(points))


def _horner(nodes, c):
    """p(t) and p'(t) of a Newton form (``_newton_form``), by Horner's rule."""
    top, pairs = c[-1], list(zip(nodes[-2::-1], c[-2::-1]))

    def at(t):
        value, slope = top, 0.0
        for node, coefficient in pairs:
            slope = slope * (t - node) + value
            value = value * (t - node) + coefficient
        return value, slope
    return at


def _point_terms(nodes, c, t) -> list:
    """What each point adds to a Newton form (``_newton_form``) at t: the sum of the
    magnitudes of its two terms (a sum of magnitudes: a point's terms can cancel at t
    without the series being short)."""
    sums, product = [], 1.0
    for i in range(0, len(nodes), 2):
        first = abs(c[i] * product)
        product *= t - nodes[i]
        sums.append(first + abs(c[i + 1] * product))
        product *= t - nodes[i + 1]
    return sums


def _interpolated_zero(points, start, lo, hi):
    """A zero in (lo, hi) of the Hermite interpolant of ``points`` ((t, g, g')), by Newton
    from ``start`` to rounding; None where Newton leaves (lo, hi) or does not settle. Times
    are taken from lo (the divided differences then keep their digits).

    Also None where the series in the points does not clearly converge at the zero: the
    last point adds more there than ``_CONVERGING`` times what the one before it adds
    (``_point_terms``). That is a sign of points far apart for g's time scale, where the
    interpolant can be worse than the cubic of the first two (model I at 10 ms steps, the
    bimorph at 120 Hz: worse in 13 of its 17 impacts). A heuristic: in doubt the search
    starts from the cubic, at the cost of the cubic's iterations.
    """
    nodes, c = _newton_form([(t - lo, g, r) for t, g, r in points])
    at = _horner(nodes, c)
    s, settled, width = start - lo, 1e-12 * (hi - lo), hi - lo
    for _ in range(12):
        value, slope = at(s)
        if slope == 0.0:
            return None
        nxt = s - value / slope
        if not 0.0 < nxt < width:
            return None
        if abs(nxt - s) <= settled:
            break
        s = nxt
    else:
        return None
    added = _point_terms(nodes, c, nxt)
    return lo + nxt if added[-1] <= _CONVERGING * added[-2] else None


class EventSearch:
    """The master's search for contacts and switches inside a step. Uses the master's
    ``_go``, ``_signed``, ``_curvature``, ``_engaged``, ``_past``, ``s`` (settings) and
    ``stats``."""

    def _polish(self) -> float:
        """s: a Newton step this short ends a zero's location (a time error grows from
        impact to impact, so impacts are placed far inside the event tolerance)."""
        return _POLISH * self.s.event_tolerance

    def _dip_possible(self, ga, ra, gb, rb, h) -> bool:
        """Can g, known at both ends of an interval of length h, reach 0 inside it?

        With |g''| <= a, g(tau) >= max(left, right): left = ga + ra tau - a tau^2 / 2 from
        the start, right = gb - rb (h - tau) - a (h - tau)^2 / 2 from the end. Both are
        concave, so the lowest point of their maximum lies at an end or where they cross;
        left - right is affine in tau (the squares cancel): one crossing at most.
        """
        a = self._curvature()
        tol = -self.s.gap_tolerance
        if stays_open(ga, ra, h, a, tol) or stays_open(gb, -rb, h, a, tol):
            return False
        lowest = min(max(ga, gb - rb * h - 0.5 * a * h * h),
                     max(ga + ra * h - 0.5 * a * h * h, gb))
        slope = ra - rb - a * h
        if slope != 0.0:
            tau = -(ga - gb + rb * h + 0.5 * a * h * h) / slope
            if 0.0 < tau < h:
                lowest = min(lowest, ga + ra * tau - 0.5 * a * tau * tau)
        return lowest < tol

    def _search(self, saved, t0, ta, ga, ra, tb, gb, rb, h=None):
        """First zero of the signed gap in (ta, tb]; the FMUs are at tb on entry, a step of
        h (default tb - t0) from the saved state at t0.

        Returns the event time with the FMUs there, or None with the FMUs at tb: taken back
        there once, at the end (``_seek`` leaves them where its last point was), by that
        same step (the same bits, and the FMUs' propagator for h).
        """
        hit, at = self._seek(saved, t0, ta, ga, ra, tb, gb, rb, tb)
        if hit is None and at != tb:
            self._go(saved, t0, tb - t0 if h is None else h)
        return hit

    def _seek(self, saved, t0, ta, ga, ra, tb, gb, rb, at):
        """(zero or None, where the FMUs are): ``_search`` of (ta, tb] with the FMUs at time
        ``at``. Points are reached from the saved state, so a part of the interval ruled
        out needs the FMUs nowhere: a re-step to its end that another rollback followed
        would be wasted."""
        if ga <= 0.0 < ra:
            return self._seek_after_contact(saved, t0, ta, ga, ra, tb, gb, rb, at)
        if gb < -self.s.gap_tolerance and ga > 0.0:
            hit = self._locate(saved, t0, ta, ga, ra, tb, gb, rb)
            return hit, hit
        if gb <= 0.0 or not self._dip_possible(ga, ra, gb, rb, tb - ta) \
                or tb - ta < _MIN_SEARCH_INTERVAL:
            return None, at
        tm = 0.5 * (ta + tb)
        self._go(saved, t0, tm - t0)
        gm, rm = self._signed()
        hit, at = self._seek(saved, t0, ta, ga, ra, tm, gm, rm, tm)
        if hit is not None:
            return hit, at
        return self._seek(saved, t0, tm, gm, rm, tb, gb, rb, at)

    def _seek_after_contact(self, saved, t0, ta, ga, ra, tb, gb, rb, at):
        """``_seek`` of (ta, tb] when the tips separate at ta (g(ta) ~ 0, g' > 0).

        The bound g >= g(ta) + g'(ta) t - a t^2 / 2 keeps the gap open up to the peak of
        the bound, t = g'/a; the search restarts from there, where g > 0.
        """
        if gb > 0.0 and not self._dip_possible(ga, ra, gb, rb, tb - ta):
            return None, at  # the bounds from both ends keep the gap open: no probe needed
        a = self._curvature()
        step = min(ra / a, 0.5 * (tb - ta))
        while True:
            tp = ta + step
            self._go(saved, t0, tp - t0)
            gp, rp = self._signed()
            if gp > 0.0:
                break
            if step < _MIN_SEARCH_INTERVAL:
                return tp, tp   # closed again at once: contact at tp
            step *= 0.25
        return self._seek(saved, t0, tp, gp, rp, tb, gb, rb, tp)

    def _locate(self, saved, t0, lo, glo, rlo, hi, ghi, rhi):
        """Safeguarded Newton for the zero of g in [lo, hi] (g(lo) > 0 >= g(hi)).

        The first guess is the zero of the Hermite interpolant of g and g' at both ends and
        at the master's ``_past`` points (the same free flight: the septic of two is about
        2e-10 s off at 1 ms steps of the impact-rich run, so Newton's step from it is taken
        without evaluation), where its series in the points converges
        (``_interpolated_zero``), else of the cubic at both ends (about 2e-7 s off).
        Newton's error after a step s is at most C s^2, C = max|g''| / (2 |g'|)
        (with the acceleration bound): once that is below a thousandth of the tolerance,
        the last step is taken without another evaluation, so impact times are far inside
        the tolerance (a time error grows from impact to impact) at no extra iteration.
        """
        tol = self.s.event_tolerance
        polish = self._polish()
        curvature = self._curvature()
        past = self._past
        # earlier points of the same free flight (starts of earlier steps, so before lo: the
        # times are distinct), nearest first: a closer first guess, by Newton on their
        # interpolant from the secant's zero, where it settles and the series in the points
        # converges (else the cubic's)
        tau = _interpolated_zero([(lo, glo, rlo), (hi, ghi, rhi), *reversed(past)],
                                 lo + glo / (glo - ghi) * (hi - lo), lo, hi) if past else None
        if tau is None:
            tau = _hermite_zero(lo, glo, rlo, hi, ghi, rhi)
        while True:
            if not lo < tau < hi:
                tau = 0.5 * (lo + hi)
            self._go(saved, t0, tau - t0)
            g, r = self._signed()
            self.stats.root_iterations += 1
            if g > 0.0:
                lo = tau
            else:
                hi = tau
            if hi - lo <= tol or r == 0.0:
                return tau
            step = -g / r
            if abs(step) <= polish:
                return tau
            if curvature * step * step <= 2.0 * abs(r) * polish and lo < tau + step < hi:
                self._go(saved, t0, tau + step - t0)
                return tau + step
            tau += step

    def _bisect(self, saved, t0, h, passed) -> float:
        """Time in (t0, t0 + h] at which ``passed()`` turns true, bisected to the switch
        tolerance (for switches that decide what comes next, not jumps of the state); FMUs
        left just past it."""
        lo, hi = t0, t0 + h
        while hi - lo > self.s.switch_tolerance:
            mid = 0.5 * (lo + hi)
            self._go(saved, t0, mid - t0)
            self.stats.root_iterations += 1
            if passed():
                hi = mid
            else:
                lo = mid
        self._go(saved, t0, hi - t0)
        return hi

    def _locate_switch(self, saved, t0, h, before: bool) -> float:
        """Time at which ``engaged`` leaves the value ``before``; FMUs left there."""
        return self._bisect(saved, t0, h, lambda: self._engaged() != before)
