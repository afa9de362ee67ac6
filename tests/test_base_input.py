"""The beams driven through the input a_base (external_base): exact against closed forms,
independent of the step length, energy ledger closed; and the same through the FMUs
(held input and first-order hold by fmi2SetRealInputDerivatives)."""
import math

import numpy as np
import pytest

from piezofmu.fmi.beam_slave import driving_beam_from, piezo_bimorph_from
from piezofmu.fmi.variables import DRIVING_BEAM, PIEZO_BIMORPH

M, K, ZETA = 1.0e-3, 10.0, 0.02
WN = math.sqrt(K / M)
WD = WN * math.sqrt(1 - ZETA**2)


def _defaults(variables, **values):
    out = {v.name: v.start for v in variables if v.causality == "parameter"}
    out.update(values)
    return out


def _beam(**values):
    # base_correction off: the closed forms below are those of a point mass on a spring
    return driving_beam_from(_defaults(DRIVING_BEAM, mass=M, stiffness=K, damping_ratio=ZETA,
                                       external_base=True, base_correction=False, **values))


def _relative_constant(a0, t):
    """q(t) of m q'' + c q' + k q = -m a0 from rest: the step response."""
    decay = np.exp(-ZETA * WN * t)
    return -a0 / WN**2 * (1 - decay * (np.cos(WD * t) + ZETA * WN / WD * np.sin(WD * t)))


def _relative_ramp(j, t):
    """q(t) of m q'' + c q' + k q = -m j t from rest: particular -j (t - 2 zeta / wn) / wn^2
    plus the free response that cancels its initial value and rate."""
    q0 = 2 * ZETA * j / WN**3            # -q_p(0)
    v0 = j / WN**2                       # -q_p'(0)
    decay = np.exp(-ZETA * WN * t)
    # free response with q(0) = -q_p(0) = -2 zeta j / wn^3, q'(0) = -q_p'(0) = j / wn^2
    free = decay * (-q0 * np.cos(WD * t) + (v0 - ZETA * WN * q0) / WD * np.sin(WD * t))
    return -j / WN**2 * (t - 2 * ZETA / WN) + free


def _run(sub, a0, j, steps):
    """Relative tip deflection z - zb at the end of each step (input a0 + j t)."""
    sub.set_initial(0.0, 0.0, 0.0)
    out = []
    for h in steps:
        sub.set_base_input(a0 + j * sub.time, j)
        sub.step(h)
        zb, _ = sub.base_motion()
        out.append(sub.z - zb)
    return np.array(out)


@pytest.mark.parametrize("a0, j", [(2.0, 0.0), (0.0, 30.0)])
def test_beam_matches_closed_form(a0, j):
    times = np.linspace(0.05, 1.0, 20)
    got = _run(_beam(), a0, j, np.diff(np.concatenate(([0.0], times))))
    want = _relative_constant(a0, times) if j == 0.0 else _relative_ramp(j, times)
    assert np.max(np.abs(got - want)) <= 1e-9 * np.max(np.abs(want))
    # the base itself: zb = a0 t^2 / 2 + j t^3 / 6 exactly
    sub = _beam()
    _run(sub, a0, j, [1.0])
    assert sub.base_motion() == pytest.approx((a0 / 2 + j / 6, a0 + j / 2), rel=1e-13)


@pytest.mark.parametrize("j", [0.0, 30.0])
def test_long_step_equals_many_short_steps(j):
    a0 = 1.5
    long = _beam(z_base_start=1e-3, zdot_base_start=-0.02)
    _run(long, a0, j, [0.4])
    short = _beam(z_base_start=1e-3, zdot_base_start=-0.02)
    _run(short, a0, j, [0.4 / 64] * 64)
    for got, want in zip((long.z, long.zdot, *long.base_motion()),
                         (short.z, short.zdot, *short.base_motion())):
        assert got == pytest.approx(want, rel=1e-11, abs=1e-14)
    for name in long.ledger:
        assert long.ledger[name] == pytest.approx(short.ledger[name], rel=1e-9, abs=1e-18)


def test_energy_ledger_closes_with_a_ramped_base():
    """work_base + work_contact = stored(t) - stored(0) + dissipated + harvested."""
    values = _defaults(PIEZO_BIMORPH, base_excited=True, external_base=True,
                       parameters_from="geometry", zdot_base_start=0.05)
    sub = piezo_bimorph_from(values)
    sub.set_initial(0.0, 0.0, 0.05)
    for k in range(40):
        sub.set_base_input(3.0 * math.sin(k), 200.0 * math.cos(k))
        sub.step(1e-3, force=0.01 * math.cos(3 * k))
        if k == 20:
            sub.apply_impulse(1e-5)
    led = sub.ledger
    inflow = led["work_base"] + led["work_contact"]
    outflow = (sub.stored_energy() - sub.initial_stored + led["energy_dissipated"]
               + led["energy_harvested"])
    assert led["work_base"] != 0.0 and led["energy_harvested"] > 0.0
    assert inflow == pytest.approx(outflow, rel=1e-9)


def test_fmu_first_order_hold_matches_closed_form(instantiate):
    """Through the FMU: a_base set, its slope by fmi2SetRealInputDerivatives, long steps."""
    beam = instantiate("DrivingBeam", mass=M, stiffness=K, damping_ratio=ZETA,
                       external_base=True, base_correction=False)
    j, times = 30.0, [0.25, 0.5, 0.75, 1.0]
    for t in times:
        beam.set(a_base=j * beam.time)
        beam.set_derivative("a_base", j)
        beam.step(0.25)
        z, zb = beam.get("z", "z_base")
        assert z - zb == pytest.approx(_relative_ramp(j, t), rel=1e-9)
        assert zb == pytest.approx(j * t**3 / 6, rel=1e-12)


def test_fmu_input_derivative_applies_to_one_step(instantiate):
    """Without a new fmi2SetRealInputDerivatives the next step holds a_base."""
    ramped = instantiate("DrivingBeam", external_base=True)
    ramped.set(a_base=1.0)
    ramped.set_derivative("a_base", 10.0)
    ramped.step(0.1)
    ramped.step(0.1)
    held = instantiate("DrivingBeam", external_base=True)
    held.set(a_base=1.0)
    held.step(0.1)
    # step 1: zbd = 1 * 0.1 + 10 * 0.1**2 / 2 = 0.15; step 2 holds a = 1: zbd += 0.1
    assert ramped.get("zdot_base") == pytest.approx(0.25, rel=1e-13)
    assert held.get("zdot_base") == pytest.approx(0.1, rel=1e-13)


@pytest.mark.parametrize("name", ["DrivingBeam", "PiezoBimorph", "ImpactController"])
def test_derivative_of_an_input_without_one_is_fmi2error(instantiate, name):
    from piezofmu.cosim.instance import FmuError
    fmu = instantiate(name, external_base=True)
    other = "z_base" if name == "ImpactController" else "f_contact"
    with pytest.raises(FmuError, match=f"{other} takes no derivatives"):
        fmu.set_derivative(other, 1.0)


def test_controller_integrates_a_base(instantiate):
    """The controller's rack follows the integrated base: x as for the same z_base input."""
    ext = instantiate("ImpactController", external_base=True, zdot_base_start=0.05)
    direct = instantiate("ImpactController")
    for _ in range(5):
        ext.set(a_base=-2.0)
        ext.set_derivative("a_base", 4.0)
        ext.step(0.01)
    # per step of 0.01 s from a = -2 with slope 4: zb'' = -2 + 4 tau, exact polynomials
    z, v = 0.0, 0.05
    for _ in range(5):
        h = 0.01
        z, v = z + v * h - h * h + 4 * h**3 / 6, v - 2 * h + 2 * h * h
    direct.set(z_base=z)
    assert ext.get("x") == pytest.approx(direct.get("x"), rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("name", ["DrivingBeam", "ImpactController"])
def test_state_with_an_external_base_round_trips(instantiate, name):
    """Get/set and serialize the FMU state with the base states and a set input derivative:
    a rollback repeats the ramped step exactly (what the master's event location needs)."""
    fmu = instantiate(name, external_base=True, zdot_base_start=0.1)
    out = "z" if name == "DrivingBeam" else "x"
    fmu.set(a_base=-3.0)
    fmu.set_derivative("a_base", 40.0)
    saved = fmu.get_state()
    data = fmu.serialize(saved)
    fmu.step(0.05)
    first = fmu.get(out)
    fmu.set_state(saved)
    fmu.step(0.05)
    assert fmu.get(out) == first
    restored = fmu.deserialize(data, 0.0)
    fmu.set_state(restored)
    fmu.step(0.05)
    assert fmu.get(out) == first
    fmu.free_state(saved)
    fmu.free_state(restored)


def test_restoring_a_state_restores_its_input_derivative(instantiate):
    """A state saved before fmi2SetRealInputDerivatives restores a held input."""
    fmu = instantiate("DrivingBeam", external_base=True)
    fmu.set(a_base=1.0)
    saved = fmu.get_state()
    fmu.set_derivative("a_base", 50.0)
    fmu.set_state(saved)
    fmu.step(0.1)
    assert fmu.get("zdot_base") == pytest.approx(0.1, rel=1e-13)    # held: a * h
    fmu.free_state(saved)
