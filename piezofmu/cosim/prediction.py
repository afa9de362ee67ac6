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
"""
import math

import numpy as np

MIN_ORDER = 3       # g, g', g'', g''': the least that makes the bound useful
MAX_ORDER = 7       # what the beam FMUs give; more costs reads for little gain
MARGIN = 2.0        # B = MARGIN * the largest |g^(N)| seen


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
        """The first s in (0, h] where L falls to zero (L(s) >= 0 up to rounding), or None
        when L stays positive. Roots with a small imaginary part count as real (a near
        touch is stopped at, not stepped over)."""
        n = self.order
        # in u = s / h (coefficients of comparable size), highest power first
        scaled = [-bound * h ** n / self.factorial] + [self.c[k] * h ** k
                                                      for k in range(n - 1, -1, -1)]
        while scaled and scaled[0] == 0.0:
            scaled.pop(0)
        if len(scaled) < 2:
            return None
        companion = np.diag(np.ones(len(scaled) - 2), -1)
        companion[0, :] = [-x / scaled[0] for x in scaled[1:]]
        roots = np.linalg.eigvals(companion)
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
