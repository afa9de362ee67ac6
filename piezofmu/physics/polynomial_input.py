"""expm(M h) of a system driven by a polynomial input, from its structure, for any h.

A beam whose base follows an input acceleration (``base_motion.ExternalBase``) has the
augmented matrix M = [[A, B], [0, N]]: the beam's states (q, q', v) with a diagonalizable
A = V diag(l) V^-1, and the input's generator (F, zb, zb', a, j) with a nilpotent N
(N^p = 0: a Jordan chain, which is why M itself has no eigenvector basis). Then

    expm(M h) = [[V diag(e^{l h}) V^-1, sum_k V diag(psi_k(l, h)) V^-1 B N^k],
                 [0,                    sum_k N^k h^k / k!]],          k = 0 .. p - 1,

psi_k(l, h) = int_0^h e^{l (h - s)} s^k / k! ds = h^(k+1) phi_{k+1}(l h), with the
exponential integrals phi_m(z) = sum_j z^j / (j + m)!: linear in the weights e^{l h},
psi_k(l, h) (complex) and h^k, so one real map is made once and a new h costs the few
weights and one product (a block exponential costs ~50 times more).

phi_m(z) is evaluated without cancellation: for |z| < 1 the series of phi_p (17 terms:
remainder below 1e-18 of it) and phi_m = 1/m! + z phi_{m+1} downwards; for |z| >= 1,
phi_0 = e^z and phi_{m+1} = (phi_m - 1/m!) / z upwards (each step loses at most a factor
(m + 1) / |z| <= p of accuracy, 24 ulp in all for p = 4).
"""
import cmath
import math

import numpy as np

_SERIES_TERMS = 17


class PolynomialInputTransition:
    """Phi(h) = expm(M h) in physical coordinates (y = scale * y_balanced) for M of the
    module doc's form; ``from_matrix`` gives None where M has no such form."""

    def __init__(self, values, weight_map, order: int, n: int):
        # (l, whether l is the conjugate of the eigenvalue before it: LAPACK gives a real
        # matrix's complex pairs next to each other, and their weights are conjugates)
        values = [complex(v) for v in values]
        self._values = [(v, i > 0 and v.imag != 0.0 and v == values[i - 1].conjugate())
                        for i, v in enumerate(values)]
        self._order = order                   # p
        self._map = weight_map                # real, (2 (r + r p + p), n^2)
        weight_map.flags.writeable = False    # ExactLTI instances of one model share it
        self._square = (n, n)
        self._inverse_factorials = [1.0 / math.factorial(m) for m in range(order + 1)]
        self._series = [1.0 / math.factorial(j + order) for j in range(_SERIES_TERMS)][::-1]

    @classmethod
    def from_matrix(cls, matrix: np.ndarray, scale: np.ndarray, max_condition: float):
        """The transition of the balanced ``matrix`` (its states y_b = y / scale), or None:
        no split M = [[A, B], [0, N]] with N nilpotent and A's eigenvectors conditioned
        below ``max_condition``."""
        n = matrix.shape[0]
        for r in range(1, n):
            if np.any(matrix[r:, :r]):
                continue
            powers = _nilpotent_powers(matrix[r:, r:])
            if powers is None:
                continue
            values, vectors = np.linalg.eig(matrix[:r, :r])
            if not np.linalg.cond(vectors) < max_condition:
                continue
            return cls(values, _weight_map(matrix, r, powers, vectors, scale), len(powers), n)
        return None

    def __call__(self, h: float) -> np.ndarray:
        """Phi(h) (N x N, a new read-only array)."""
        p = self._order
        exponentials, integrals = [], []
        for value, mirrored in self._values:
            if mirrored:
                exponentials.append(exponentials[-1].conjugate())
                integrals.extend([w.conjugate() for w in integrals[-p:]])
                continue
            z = value * h
            exponentials.append(cmath.exp(z))
            scale = h
            for phi in self._phi_functions(z, exponentials[-1]):
                integrals.append(scale * phi)        # psi_k = h^(k+1) phi_{k+1}
                scale *= h
        powers, power = [], 1.0
        for _ in range(p):
            powers.append(power)                     # h^k (its 1/k! is in the map)
            power *= h
        phi = np.dot(np.array(exponentials + integrals + powers).view(float), self._map)
        phi.shape = self._square
        phi.flags.writeable = False
        return phi

    def _phi_functions(self, z: complex, exponential: complex) -> list:
        """[phi_1(z), ..., phi_p(z)] (module doc); ``exponential`` = e^z."""
        inverse = self._inverse_factorials
        if abs(z) < 1.0:
            last = 0.0
            for coefficient in self._series:
                last = last * z + coefficient        # phi_p by Horner
            out = [last]
            for m in range(self._order - 1, 0, -1):
                out.append(inverse[m] + z * out[-1])
            return out[::-1]
        out, phi = [], exponential
        for m in range(self._order):
            phi = (phi - inverse[m]) / z
            out.append(phi)
        return out


def _nilpotent_powers(block: np.ndarray):
    """[N^0, ..., N^(p-1)] of a nilpotent N (N^p = 0 exactly), or None."""
    powers = [np.eye(block.shape[0])]
    while len(powers) <= block.shape[0]:
        power = powers[-1] @ block
        if not np.any(power):
            return powers
        powers.append(power)
    return None


def _weight_map(matrix, r, powers, vectors, scale):
    """The real map from the weights' float view to Phi (module doc), physical coordinates:
    rows e^{l_i h}, then psi_k(l_i, h) for each i, then h^k, as complex rows (real part)."""
    n = matrix.shape[0]
    inverse = np.linalg.inv(vectors)
    coupled = [inverse @ matrix[:r, r:] @ power for power in powers]   # V^-1 B N^k
    rows = []
    for i in range(r):
        block = np.zeros((n, n), dtype=complex)
        block[:r, :r] = np.outer(vectors[:, i], inverse[i])
        rows.append(block)
    for i in range(r):
        for product in coupled:
            block = np.zeros((n, n), dtype=complex)
            block[:r, r:] = np.outer(vectors[:, i], product[i])
            rows.append(block)
    for k, power in enumerate(powers):
        block = np.zeros((n, n), dtype=complex)
        block[r:, r:] = power / math.factorial(k)
        rows.append(block)
    physical = (scale[:, None] / scale[None, :]).ravel()
    return real_part_map(np.array(rows).reshape(len(rows), n * n) * physical)


def real_part_map(complex_map: np.ndarray) -> np.ndarray:
    """The real matrix R with Re(z @ C) = z.view(float) @ R for complex z (C: inputs x
    outputs): rows 2i = Re C_i, rows 2i + 1 = -Im C_i."""
    real = np.empty((2 * complex_map.shape[0], complex_map.shape[1]))
    real[0::2], real[1::2] = complex_map.real, -complex_map.imag
    return real
