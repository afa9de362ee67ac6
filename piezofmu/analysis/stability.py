"""Stability of a periodic impact orbit: monodromy = product of flows and saltation matrices.

In the augmented autonomous state y = [x, s, c] the orbit is a closed curve. Starting just
after impact 1, the monodromy is

    P = S_1 Phi(dt_m) S_m ... S_2 Phi(dt_1),     Phi(dt) = expm(M dt),

with the saltation matrix of the impact at y- (reset R, impact surface h y + delta = 0):

    S = R + (f+ - R f-) h / (h f-),   f- = M y-,  f+ = M R y-.

The (s, c) rows of every factor are those of the generator alone (R is the identity there
and (f+ - R f-) vanishes there), so P = [[A, B], [0, I]]: the (s, c) block carries the two
trivial multipliers (phase and amplitude of the base motion). They are dropped; the
nontrivial multipliers are the eigenvalues of the 5x5 block A, which is the Jacobian of the
stroboscopic map x(t_1+) -> x(t_1 + nT+).
"""
import numpy as np

from .system import NX

UNIT_TOL = 1e-6


def saltation(system, y_minus, direction) -> np.ndarray:
    """Saltation matrix of an impact; infinite at zero approach speed (h f- = 0, grazing),
    where the impact map is not differentiable."""
    reset = system.reset(direction).matrix
    f_minus = system.matrix @ y_minus
    f_plus = system.matrix @ (reset @ y_minus)
    h = system.gap_row
    rate = float(h @ f_minus)
    if rate == 0.0:
        return np.full_like(reset, np.inf)
    return reset + np.outer(f_plus - reset @ f_minus, h) / rate


def monodromy(orbit) -> np.ndarray:
    """7x7 monodromy of the orbit from just after its first impact."""
    s = orbit.system
    m = orbit.m
    p = np.eye(len(orbit.after[0]))
    for k, dt in enumerate(orbit.intervals):
        j = (k + 1) % m
        p = saltation(s, orbit.before[j], orbit.directions[j]) @ s.flow.transition(dt) @ p
    return p


def multipliers(orbit):
    """(nontrivial eigenvalues sorted by decreasing modulus, 7x7 monodromy); NaN
    eigenvalues where the monodromy is not finite (an impact at zero approach speed)."""
    with np.errstate(all="ignore"):
        p = monodromy(orbit)
    if not np.all(np.isfinite(p)):
        return np.full(NX, np.nan, dtype=complex), p
    values = np.linalg.eigvals(p[:NX, :NX])
    order = np.argsort(-np.abs(values))
    return values[order], p


def classify(values, tol: float = UNIT_TOL) -> str:
    """stable / unstable, or the bifurcation the multipliers sit on within ``tol``."""
    values = np.asarray(values)
    if np.any(np.abs(values - 1.0) < tol):
        return "saddle-node (+1)"
    if np.any(np.abs(values + 1.0) < tol):
        return "period doubling (-1)"
    complex_ = values[np.abs(values.imag) > tol]
    if np.any(np.abs(np.abs(complex_) - 1.0) < tol):
        return "Neimark-Sacker (complex pair on the unit circle)"
    return "stable" if is_stable(values) else "unstable"


def is_stable(values) -> bool:
    return bool(np.max(np.abs(values)) < 1.0)


def test_functions(values) -> dict:
    """Real test functions whose sign changes mark SN, PD and NS along a branch."""
    v = np.asarray(values, dtype=complex)
    pairs = [v[i] * v[j] - 1.0 for i in range(len(v)) for j in range(i + 1, len(v))]
    return {"SN": float(np.prod(v - 1.0).real), "PD": float(np.prod(v + 1.0).real),
            "NS": float(np.prod(pairs).real) if pairs else 1.0}


GRAZING = "undefined (an impact at zero approach speed: grazing)"


def attach(orbit):
    values, p = multipliers(orbit)
    orbit.eigenvalues, orbit.monodromy = values, p
    orbit.stability = classify(values) if np.all(np.isfinite(values)) else GRAZING
    return orbit


def eigenvector(orbit, target: complex) -> np.ndarray:
    """Eigenvector (5,) of the stroboscopic Jacobian for the multiplier nearest ``target``."""
    values, vectors = np.linalg.eig(orbit.monodromy[:NX, :NX])
    k = int(np.argmin(np.abs(values - target)))
    return vectors[:, k].real / np.linalg.norm(vectors[:, k].real)
