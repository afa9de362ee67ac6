"""The FMU slaves' fast paths (piezofmu/fmi/slave_support.py): a batch of outputs read
before is served by one C-level reader, an fmi2SetReal of settable inputs by a table per
state; they give the same values as the checked paths and refuse what those refuse, with
the same messages."""
import math

import pytest
from fmpy.fmi1 import FMICallException

ERROR = 3
BEAM = dict(base_amplitude=1e-3, base_frequency=12.5, damping_ratio=0.02)


def status(call, *args):
    try:
        call(*args)
    except FMICallException as error:
        return error.status
    return 0


def outputs(instance):
    return [v.name for v in instance.description.modelVariables
            if v.causality == "output" and v.type == "Real"]


def test_a_batch_read_again_follows_steps_and_restores(instantiate):
    piezo = instantiate("PiezoBimorph", **BEAM)
    names = outputs(piezo)
    vrs = [piezo.vr(n) for n in names]
    saved = piezo.get_state()
    piezo.fmu.getReal(vrs)                                  # the batch is now known
    piezo.set(impulse=1e-4)
    piezo.step(1e-3)
    after = piezo.fmu.getReal(vrs)
    assert after == [piezo.fmu.getReal([vr])[0] for vr in vrs]
    assert after[names.index("zdot")] != 0.0 and all(math.isfinite(x) for x in after)
    piezo.set_state(saved)
    assert piezo.fmu.getReal(vrs) == [piezo.fmu.getReal([vr])[0] for vr in vrs]
    assert piezo.fmu.getReal(vrs) != after
    piezo.free_state(saved)


def test_a_batch_read_before_is_refused_where_reading_is_not_allowed(instantiate):
    beam = instantiate("DrivingBeam", **BEAM)
    vrs = [beam.vr(n) for n in outputs(beam)]
    beam.fmu.getReal(vrs)
    beam.fmu.reset()                                        # back to instantiated
    start = len(beam.messages)
    assert status(beam.fmu.getReal, vrs) == ERROR
    assert "fmi2GetReal is not allowed in state instantiated" in beam.messages[start]
    # with one unknown reference in the batch: refused and named
    beam.fmu.setupExperiment(startTime=0.0)
    beam.fmu.enterInitializationMode()
    assert status(beam.fmu.getReal, vrs + [9999]) == ERROR
    assert "unknown value reference 9999" in beam.messages[-1]


def test_setting_inputs_follows_the_state(instantiate):
    beam = instantiate("DrivingBeam", **BEAM)
    force, mass = beam.vr("f_contact"), beam.vr("mass")
    beam.fmu.setReal([force], [0.25])
    assert beam.fmu.getReal([force]) == [0.25]
    # a parameter in stepComplete, alone or next to an input: refused, nothing set
    for vrs, values in (([mass], [1.0]), ([force, mass], [0.5, 1.0])):
        assert status(beam.fmu.setReal, vrs, values) == ERROR
        assert "parameter mass is fixed" in beam.messages[-1]
        assert beam.fmu.getReal([force, mass]) == [0.25, BEAM.get("mass", 1.0e-3)]
    assert status(beam.fmu.setReal, [force], [math.inf]) == ERROR
    assert "f_contact must be a finite Real" in beam.messages[-1]
    assert status(beam.fmu.setReal, [beam.vr("z")], [0.0]) == ERROR
    assert "z is an output variable" in beam.messages[-1]
    assert beam.fmu.getReal([force]) == [0.25]


@pytest.mark.parametrize("length", [1e-3, 0.0])
def test_do_step_fast_path_steps_and_a_zero_step_changes_nothing(instantiate, length):
    beam = instantiate("DrivingBeam", **BEAM)
    beam.step(1e-3)
    before = beam.get(*outputs(beam))
    beam.step(length)
    after = beam.get(*outputs(beam))
    assert (after == before) == (length == 0.0)


def test_output_derivatives_asked_again_answer_and_refuse_alike(instantiate):
    """The derivative channel keeps a plan per batch: the same batch asked twice gives the
    same values, and what it cannot give is refused each time, naming it."""
    base = instantiate("BaseExcitation", amplitude=4e-3, frequency=14.0)
    base.step(1e-3)
    fmu, a_base, z_base = base.fmu, base.vr("a_base"), base.vr("z_base")
    rate = fmu.getRealOutputDerivatives([a_base, z_base], [1, 1])
    assert rate == fmu.getRealOutputDerivatives([a_base, z_base], [1, 1])
    assert rate[1] == pytest.approx(base.get("zdot_base"), rel=1e-14)
    omega = 2 * math.pi * 14.0
    assert rate[0] == pytest.approx(-omega**2 * rate[1], rel=1e-12)      # a = -w^2 z
    for _ in range(2):
        start = len(base.messages)
        assert status(fmu.getRealOutputDerivatives, [a_base, z_base], [1, 2]) == ERROR
        assert any("no derivative of order 2 for z_base" in m for m in base.messages[start:])
        assert status(fmu.getRealOutputDerivatives, [9999], [1]) == ERROR
        assert "no derivative of order 1 for value reference 9999" in base.messages[-1]


def test_input_derivatives_of_high_order_are_refused_naming_the_order(instantiate):
    """Orders from 8 on reach the slave as negative C ints (vr + order 2^28 >= 2^31): they
    are refused as orders, not as unknown value references, and nothing is set."""
    beam = instantiate("DrivingBeam", external_base=True)
    fmu, a_base = beam.fmu, beam.vr("a_base")
    for order, shown in ((2, "2"), (8, "8"), (14, "14"), (15, "out of 1..14")):
        start = len(beam.messages)
        assert status(fmu.setRealInputDerivatives, [a_base], [order], [1.0]) == ERROR
        assert any(f"a_base: only order 1 is supported, got order {shown}" in m
                   for m in beam.messages[start:])
    assert status(fmu.setRealInputDerivatives, [a_base], [1], [2.0]) == 0
