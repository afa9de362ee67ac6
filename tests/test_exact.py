"""The exact propagator (physics.exact.ExactLTI) and the beam step built on it: the step
matrices P(h) = [Phi; G_1; ...] against scipy's expm and a Gauss-Legendre quadrature of the
quadratic forms, for a fresh and a cached step length and for both evaluations (spectral,
block exponential); and bits that depend on (model, h) alone, not on the cache's history."""
import math

import numpy as np
import pytest
from scipy.linalg import expm

from piezofmu.fmi.beam_slave import driving_beam_from, piezo_bimorph_from
from piezofmu.fmi.variables import DRIVING_BEAM, PIEZO_BIMORPH
from piezofmu.physics import ExactLTI

# the impact-rich run of issue 13 (benchmarks/impact_rich.toml)
DRIVING = dict(mass=2e-3, stiffness=12.0, damping_ratio=0.02, base_amplitude=4e-3,
               base_frequency=14.0)
PIEZO = dict(mass=1e-3, stiffness=400.0, damping_ratio=0.01, coupling=1e-4,
             capacitance=20e-9, resistance=5e4, base_amplitude=4e-3, base_frequency=14.0)


def _values(variables, **values):
    out = {v.name: v.start for v in variables if v.causality == "parameter"}
    out.update(values)
    return out


def driving(**values):
    return driving_beam_from(_values(DRIVING_BEAM, **{**DRIVING, **values}))


def piezo(**values):
    return piezo_bimorph_from(_values(PIEZO_BIMORPH, **{**PIEZO, **values}))


def resonant_undamped():
    """An undamped beam driven at its natural frequency: M is defective (the block
    exponential is used)."""
    frequency = math.sqrt(12.0 / 2e-3) / (2 * math.pi)
    return driving(damping_ratio=0.0, base_frequency=frequency, base_correction=False)


def quadrature_gram(matrix, form, h, nodes=24):
    """int_0^h expm(M^T t) Q expm(M t) dt by Gauss-Legendre (exact to rounding for the
    smooth integrands of steps much shorter than the periods)."""
    x, w = np.polynomial.legendre.leggauss(nodes)
    total = np.zeros_like(form)
    for xi, wi in zip(x, w):
        phi = expm(matrix * h * (xi + 1) / 2)
        total += wi * h / 2 * phi.T @ form @ phi
    return total


def relative(a, b) -> float:
    """Relative distance in the Frobenius norm (0 if both are zero)."""
    scale = np.linalg.norm(b)
    return float(np.linalg.norm(a - b) / scale) if scale else float(np.linalg.norm(a))


def external_piezo():
    """A bimorph whose base follows an input acceleration: the generator is a Jordan chain
    (the block exponential is used)."""
    return piezo(external_base=True, base_excited=True)


@pytest.mark.parametrize("make, spectral", [(driving, True), (piezo, True),
                                            (resonant_undamped, False), (external_piezo, False)])
@pytest.mark.parametrize("h", [1e-3, 3.7e-4])
def test_step_matrix_is_expm_and_the_quadratic_form_integrals(make, spectral, h):
    sub = make()
    matrix, forms, lti = sub.state_matrix(), sub.quadratic_forms(), sub.lti
    assert lti.spectral is spectral
    n = matrix.shape[0]
    for _ in ("fresh", "cached"):
        p = lti.step_matrix(h)
        assert p.shape == ((len(forms) + 1) * n, n)
        assert p.flags.c_contiguous and not p.flags.writeable     # the fast product per step
        assert relative(p[:n], expm(matrix * h)) < 1e-13
        for name in lti.form_names:
            gram = lti.gram(h, name)
            # symmetric to the rounding of its cancelling modal sums (G_ab and G_ba are
            # summed in different orders)
            assert relative(gram, gram.T) < 1e-12
            # the quadrature is accurate to ~1e-15 (checked in extended precision); the
            # spectral evaluation loses ~1e-11 on the driving beam's dissipation, whose
            # excitation (14 Hz) is close to its resonance (12.3 Hz): V is less well
            # conditioned there (main's modal evaluation: the same)
            assert relative(gram, quadrature_gram(matrix, forms[name], h)) < 5e-11, name
    assert np.array_equal(lti.transition(h), lti.step_matrix(h)[:n])


def test_advance_gives_the_state_and_the_integrals_along_the_exact_path():
    sub = piezo()
    sub.set_initial(0.0, 1e-3, -0.2, 0.5)
    y0, h = sub.augmented(force=0.01), 1e-3
    y1, increments = sub.lti.advance(y0, h)
    assert relative(y1, expm(sub.state_matrix() * h) @ y0) < 1e-14
    x, w = np.polynomial.legendre.leggauss(24)
    path = [expm(sub.state_matrix() * h * (xi + 1) / 2) @ y0 for xi in x]
    for name, value in zip(sub.lti.form_names, increments):
        form = sub.quadratic_forms()[name]
        exact = sum(wi * h / 2 * y @ form @ y for wi, y in zip(w, path))
        assert value == pytest.approx(exact, rel=1e-11, abs=1e-22), name


@pytest.mark.parametrize("make", [driving, piezo, resonant_undamped, external_piezo])
def test_bits_depend_on_the_step_length_alone(make):
    """A seasoned propagator (many lengths, its cache overflowed, the last length reused)
    and a fresh one give the same bits for the same (y, h)."""
    seasoned, fresh = make().lti, make().lti
    y = np.linspace(-1e-3, 2e-3, seasoned.step_matrix(1e-3).shape[1])
    lengths = [1e-3 * (1 + 1e-9 * k) for k in range(ExactLTI._CACHE_SIZE + 5)]
    for h in [1e-3, *lengths, 1e-3, 1e-3]:
        seasoned.advance(y, h)
    for h in (1e-3, lengths[0], lengths[-1], 2.5e-4):
        a, b = seasoned.advance(y, h), fresh.advance(y, h)
        assert a[0].tobytes() == b[0].tobytes() and a[1].tobytes() == b[1].tobytes()


def test_a_restored_beam_steps_as_the_original_bit_for_bit():
    seasoned, fresh = piezo(), piezo()
    seasoned.set_initial(0.0, 1e-3, 0.0, 0.1)
    for h in (1e-3, 1e-3, 3.7e-4, 1e-3):          # 1 ms known to one, new to the other
        seasoned.step(h, force=0.02)
    seasoned.apply_impulse(1e-5)
    fresh.set_state(seasoned.get_state())
    for sub in (seasoned, fresh):
        sub.step(1e-3, force=-0.01)
    assert seasoned.x.tobytes() == fresh.x.tobytes()
    assert seasoned.ledger == fresh.ledger
    assert seasoned.kinematics() == fresh.kinematics()


def test_earlier_views_of_the_state_keep_their_values():
    sub = driving()
    sub.set_initial(0.0, 1e-3, 0.0)
    before = sub.x
    kept = before.copy()
    sub.step(1e-3)
    assert np.array_equal(before, kept) and not np.array_equal(sub.x, kept)
    sub.x = [0.0, 0.0, 0.0]
    assert np.array_equal(before, kept) and sub.z == pytest.approx(sub.base_motion()[0])


def test_kinematics_are_the_rows_and_the_stored_energy():
    sub = piezo(base_excited=True)
    sub.set_initial(0.3, 1e-3, -0.2, 0.5)
    y = sub.augmented()
    z, zdot, zb, zbd, stored = sub.kinematics()
    rows = sub.base_rows()
    assert z == pytest.approx(sub.tip_position_row() @ y, rel=1e-15)
    assert zdot == pytest.approx(sub.tip_velocity_row() @ y, rel=1e-15)
    assert (zb, zbd) == pytest.approx((rows[0] @ y, rows[1] @ y), rel=1e-15)
    assert (z, zdot, stored) == (sub.z, sub.zdot, sub.stored_energy())
    m, el = sub.model, sub.model.electrical
    q, qd, v = sub.x
    expected = (0.5 * m.rigid_mass * zbd**2 + m.base_inertia * zbd * qd + 0.5 * m.mass_q * qd**2
                + 0.5 * m.stiffness_q * q**2 + 0.5 * el.capacitance * v**2)
    assert stored == pytest.approx(expected, rel=1e-14)


@pytest.mark.parametrize("damping_ratio", [5e-324, 1e-200, 1e-120])
def test_a_vanishing_damping_steps_as_the_undamped_oscillator(damping_ratio):
    """l_i + l_j of a conjugate pair is -2 zeta omega: for zeta = 5e-324 its inverse
    overflows, and the ledger weights (exp(s h) - 1) / s must still be h. The free beam
    (1 kg, 1 N/m, no base) then moves as cos(t), and its ledger stays finite and closes."""
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")            # no overflow, no invalid value
        beam = driving(mass=1.0, stiffness=1.0, damping_ratio=damping_ratio,
                       base_amplitude=0.0, base_excited=False)
        beam.set_initial(0.0, 1e-3, 0.0)
        for h in (1e-4, 0.00390625, 0.7):
            beam.step(h)
    t = 1e-4 + 0.00390625 + 0.7
    assert beam.z == pytest.approx(1e-3 * math.cos(t), rel=1e-13)
    assert beam.zdot == pytest.approx(-1e-3 * math.sin(t), rel=1e-13)
    dissipated = beam.ledger["energy_dissipated"]
    assert 0.0 <= dissipated <= 4 * damping_ratio * 1e-6 * t + 1e-300
    assert beam.stored_energy() + dissipated == pytest.approx(beam.initial_stored, rel=1e-13)


@pytest.mark.parametrize("make", [external_piezo, lambda: driving(external_base=True),
                                  lambda: driving(external_base=True, damping_ratio=0.0)])
def test_an_external_base_steps_by_its_polynomial_structure(make):
    """M = [[A, B], [0, N]] with N nilpotent (the input's Jordan chain): Phi from the
    exponential integrals phi_k (series below |l h| = 1, recurrence above), as expm; the
    energy integrals still from the block exponential, made only when asked for."""
    sub = make()
    lti, matrix = sub.lti, sub.state_matrix()
    assert not lti.spectral and lti._polynomial is not None
    for h in (1e-9, 1e-6, 3.7e-4, 1e-3, 1e-2, 0.1, 1.0):
        assert relative(lti.transition(h), expm(matrix * h)) < 2e-12, h
        assert lti._steps[h][1] is None                    # no Gram stack yet
    y = np.linspace(-1e-3, 2e-3, matrix.shape[0])
    y1, increments = lti.advance(y, 1e-3)
    assert np.array_equal(y1, lti.transition(1e-3) @ y)
    assert relative(lti.gram(1e-3, "energy_dissipated"),
                    quadrature_gram(matrix, sub.quadratic_forms()["energy_dissipated"],
                                    1e-3)) < 5e-11


@pytest.mark.parametrize("matrix", [np.array([[0.0, 1.0], [-400.0, -0.4]]),   # spectral
                                    np.array([[0.0, 1.0], [0.0, 0.0]])])       # defective
def test_a_system_without_quadratic_forms_steps_by_its_exponential(matrix):
    """ExactLTI with no forms (no ledger) is a plain exact propagator: y(h) = expm(M h) y."""
    lti = ExactLTI(matrix, {})
    y0 = np.array([1e-3, -0.02])
    for h in (1e-3, 3.7e-4, 1e-3):
        y1, integrals = lti.advance(y0, h)
        np.testing.assert_allclose(y1, expm(matrix * h) @ y0, rtol=1e-13, atol=1e-18)
        assert len(integrals) == 0


def _immutable(value) -> bool:
    """True for a value no instance can change: a read-only array, a number, a string,
    None, a polynomial transition (never changed after it is made), a tuple of those."""
    from piezofmu.physics.polynomial_input import PolynomialInputTransition
    if isinstance(value, np.ndarray):
        return not value.flags.writeable
    if isinstance(value, tuple):
        return all(map(_immutable, value))
    if isinstance(value, PolynomialInputTransition):
        return not value._map.flags.writeable
    return value is None or isinstance(value, (int, float, str))


@pytest.mark.parametrize("make", [driving, piezo, resonant_undamped, external_piezo])
def test_instances_of_one_model_share_only_immutable_parts(make):
    """The parts of ExactLTI that depend on (M, forms) alone are made once per process;
    each instance keeps its own step cache and buffers, so stepping one leaves another
    as it was, and the bits are those of parts made afresh."""
    from piezofmu.physics import exact
    first, second = make().lti, make().lti
    shared = {name for name, value in vars(first).items() if vars(second)[name] is value}
    assert {"_spectral", "_polynomial", "_matrix", "form_names"} <= shared
    assert all(_immutable(vars(first)[name]) for name in shared), shared
    y = np.linspace(-1e-3, 2e-3, first.step_matrix(1e-3).shape[1])
    stepped = first.advance(y, 1e-3)
    assert not second._steps and second._last[0] is None
    exact._parts_of.cache_clear()
    afresh = make().lti
    assert all(vars(afresh)[name] is not vars(first)[name] for name in shared
               if isinstance(vars(first)[name], np.ndarray))     # made again
    again = afresh.advance(y, 1e-3)
    assert stepped[0].tobytes() == again[0].tobytes()
    assert stepped[1].tobytes() == again[1].tobytes()


def test_a_model_of_other_forms_or_matrix_gets_its_own_parts():
    """The per-process parts are keyed by M and every named form: the same M with the
    forms doubled has Gram matrices exactly twice (a power of two), another M its own
    expm."""
    sub = piezo()
    matrix, forms = sub.state_matrix(), sub.quadratic_forms()
    one, doubled = ExactLTI(matrix, forms), ExactLTI(matrix, {n: 2 * q for n, q in forms.items()})
    renamed = ExactLTI(matrix, {f"{n}'": q for n, q in forms.items()})
    assert renamed.form_names == tuple(f"{n}'" for n in forms)
    for name in forms:
        assert np.array_equal(doubled.gram(1e-3, name), 2 * one.gram(1e-3, name)), name
    other = piezo(damping_ratio=0.03)
    assert relative(other.lti.transition(1e-3), expm(other.state_matrix() * 1e-3)) < 1e-13
    assert relative(one.transition(1e-3), expm(matrix * 1e-3)) < 1e-13


@pytest.mark.parametrize("make", [driving, piezo, resonant_undamped, external_piezo])
def test_a_lazy_step_gives_the_same_bits_with_or_without_its_gram_rows(make):
    """advance_lazily of a length whose Gram rows are made (the integrals at once) and of
    one whose are not (they wait; ``integrals`` gives them later): the same y(t + h) and
    the same integrals, bit for bit, over random states and lengths."""
    seasoned, fresh = make().lti, make().lti
    rng = np.random.default_rng(13)
    n = seasoned.step_matrix(1e-3).shape[1]
    for h in 10.0 ** rng.uniform(-6, -2, size=8):
        seasoned.step_matrix(h)                          # its Gram rows made
        for _ in range(25):
            y = rng.normal(size=n) * 10.0 ** rng.uniform(-6, 1, size=n)
            made, waiting = seasoned.advance_lazily(y, h), fresh.advance_lazily(y, h)
            assert waiting[1] is None or not fresh.spectral     # the block path: at once
            assert made[0].tobytes() == waiting[0].tobytes()
            assert made[1] == fresh.integrals(y, h).tolist() == (waiting[1] or made[1])
            assert made[0].tobytes() == fresh.propagate(y, h).tobytes()
            fresh = make().lti                           # none made again
