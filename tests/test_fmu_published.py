"""fmi2GetReal served by the status shim from the outputs a slave publishes
(piezofmu/fmi/published.py): the same values and statuses as the slave's own path, which
is not entered for a read of valid outputs, and never a stale value: every case that
changes or delays an output (a step, a set input a feedthrough output depends on, the
beam's lazy ledger, a restored state, a reset, the error and terminated states, fmi2Fatal)
leaves the table as the slave's path would answer.

The slave's own path is forced by adding a parameter to the batch: the shim publishes
outputs only, so the whole call goes to the slave.
"""
import sys

import pytest
from fmpy.fmi1 import FMICallException

from piezofmu.cosim.instance import FmuError
from piezofmu.fmi.published import NoTable
from piezofmu.packaging.build import slave_module_name

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="the shim is Linux only")
BEAM = dict(base_amplitude=1e-3, base_frequency=12.5, damping_ratio=0.02, base_excited=True,
            zdot_start=0.05)
CONTROLLER = dict(lever_gain=1.0)
PARAMETER = {"DrivingBeam": "mass", "PiezoBimorph": "mass", "ImpactController": "lever_gain",
             "ContactForce": "stiffness", "BaseExcitation": "amplitude"}


def outputs(inst):
    return [v.name for v in inst.description.modelVariables
            if v.causality == "output" and v.type == "Real"]


class Entered:
    """Counts the calls of the slave class's get_real (the Python path of fmi2GetReal)."""

    def __init__(self, monkeypatch, name):
        cls = getattr(sys.modules[slave_module_name(name)], name)
        own = cls.get_real
        self.calls = 0

        def counted(slave, vrs, *args):
            self.calls += 1
            return own(slave, vrs, *args)
        monkeypatch.setattr(cls, "get_real", counted)


def both(inst, names=None):
    """(served, the slave's): the values of ``names`` (default all Real outputs) read
    alone, and read with a parameter in the batch."""
    names = names or outputs(inst)
    vrs = [inst.vr(n) for n in names]
    served = inst.fmu.getReal(vrs)
    slave = inst.fmu.getReal(vrs + [inst.vr(PARAMETER[inst.description.modelName])])[:-1]
    return served, slave


def assert_same(inst, names=None):
    served, slave = both(inst, names)
    assert served == slave
    return served


def refused(status, call, *args):
    """True if ``call(*args)`` returns ``status`` (fmpy raises for a status > warning)."""
    with pytest.raises(FMICallException) as error:
        call(*args)
    return error.value.status == status


@pytest.mark.parametrize("name", ["DrivingBeam", "PiezoBimorph"])
def test_a_beam_read_is_served_without_the_slave_and_follows_steps_and_states(
        instantiate, monkeypatch, name):
    beam = instantiate(name, **BEAM)
    entered = Entered(monkeypatch, name)
    first = beam.fmu.getReal([beam.vr(n) for n in outputs(beam)])
    assert entered.calls == 0
    saved = beam.get_state()
    for h in (1e-3, 1e-3, 2e-3):
        beam.set(impulse=1e-5)
        beam.step(h)
        assert assert_same(beam) != first
    assert beam.get("zdot") != first[outputs(beam).index("zdot")]
    after = beam.fmu.getReal([beam.vr(n) for n in outputs(beam)])
    beam.set_state(saved)                   # a rollback: the table as it was
    calls = entered.calls
    assert beam.fmu.getReal([beam.vr(n) for n in outputs(beam)]) == first
    assert entered.calls == calls
    assert assert_same(beam) == first
    beam.free_state(saved)
    # a serialized state restored: the reference path, then served again
    data = beam.serialize(beam.get_state())
    beam.step(1e-3)
    restored = beam.deserialize(data, beam.time)
    beam.set_state(restored)
    assert assert_same(beam) == first
    beam.step(2e-3)
    calls = entered.calls
    served = beam.fmu.getReal([beam.vr(n) for n in outputs(beam)])
    assert entered.calls == calls and served not in (first, after)
    assert assert_same(beam) == served


def test_the_lazy_ledger_of_a_new_length_is_never_served_stale(instantiate, monkeypatch):
    piezo = instantiate("PiezoBimorph", **BEAM)
    entered = Entered(monkeypatch, "PiezoBimorph")
    piezo.step(1e-3)
    piezo.get("energy")                     # the length's Gram part now exists
    piezo.step(1e-3)
    calls = entered.calls
    tips = piezo.fmu.getReal([piezo.vr("z"), piezo.vr("zdot")])
    assert entered.calls == calls
    # a new length: z and zdot served, the ledger computed by the slave when read
    before = piezo.get("energy", "work_base")
    piezo.step(1.234e-3)
    assert piezo.fmu.getReal([piezo.vr("z")]) != tips[:1]
    assert entered.calls == calls
    ledger = piezo.fmu.getReal([piezo.vr("energy"), piezo.vr("work_base")])
    assert entered.calls == calls + 1 and ledger != before
    assert piezo.fmu.getReal([piezo.vr("energy"), piezo.vr("work_base")]) == ledger
    assert entered.calls == calls + 1       # published now
    assert_same(piezo)
    # a state saved after a new length, restored after more steps
    piezo.step(1.5e-3)
    saved = piezo.get_state()
    expected = assert_same(piezo)
    piezo.step(1e-3)
    piezo.set_state(saved)
    assert piezo.fmu.getReal([piezo.vr(n) for n in outputs(piezo)]) == expected
    piezo.free_state(saved)


@pytest.mark.parametrize("name, inputs", [
    ("ContactForce", {"z_lower": 2e-3, "z_upper": 1e-3, "zdot_lower": 0.1}),
    ("ImpactController", {"z_base": 3e-3}),
])
def test_a_set_input_that_an_output_depends_on_is_followed(instantiate, monkeypatch, name,
                                                           inputs):
    inst = instantiate(name, **(CONTROLLER if name == "ImpactController" else {}))
    entered = Entered(monkeypatch, name)
    inst.step(1e-3)
    before = assert_same(inst)
    calls = entered.calls
    assert inst.fmu.getReal([inst.vr(n) for n in outputs(inst)]) == before
    assert entered.calls == calls
    for key, value in inputs.items():
        inst.fmu.setReal([inst.vr(key)], [value])
    after = inst.fmu.getReal([inst.vr(n) for n in outputs(inst)])
    assert entered.calls == calls + 1 and after != before     # published by the slave
    assert assert_same(inst) == after
    inst.step(1e-3)
    assert_same(inst)


def test_states_that_refuse_or_precede_reads_go_to_the_slave(instantiate, monkeypatch):
    beam = instantiate("DrivingBeam", **BEAM)
    entered = Entered(monkeypatch, "DrivingBeam")
    vrs = [beam.vr(n) for n in outputs(beam)]
    beam.step(1e-3)
    beam.fmu.reset()                        # instantiated: refused, with the slave's message
    start = len(beam.messages)
    assert refused(3, beam.fmu.getReal, vrs)
    assert "fmi2GetReal is not allowed in state instantiated" in beam.messages[start]
    beam.fmu.setupExperiment(startTime=0.0)
    beam.fmu.enterInitializationMode()      # initialization: the start values, by the slave
    calls = entered.calls
    assert beam.fmu.getReal(vrs) == [0.0] * len(vrs)
    assert entered.calls == calls + 1
    beam.fmu.exitInitializationMode()
    beam.time = 0.0
    assert assert_same(beam)[0] == 0.0
    beam.step(1e-3)
    stepped = assert_same(beam)
    beam.fmu.terminate()                    # terminated: the last values, served
    calls = entered.calls
    assert beam.fmu.getReal(vrs) == stepped and entered.calls == calls


def test_after_a_failed_step_reads_give_what_the_slave_gives(instantiate, tmp_path):
    path = tmp_path / "short.csv"
    path.write_text("time,acceleration\n0,1\n0.1,2\n")
    base = instantiate("BaseExcitation", kind="record", record_file=str(path))
    base.step(0.05)
    assert_same(base)
    with pytest.raises(FmuError, match="doStep failed"):
        base.step(0.1)                      # state error
    assert_same(base)


def test_after_fmi2_fatal_every_read_is_fatal(instantiate, monkeypatch):
    beam = instantiate("DrivingBeam", **BEAM)
    vrs = [beam.vr(n) for n in outputs(beam)]
    beam.fmu.getReal(vrs)
    cls = getattr(sys.modules[slave_module_name("DrivingBeam")], "DrivingBeam")

    def broken(slave, *args):
        raise RuntimeError("a bug")
    monkeypatch.setattr(cls, "do_step", broken)
    assert refused(4, beam.fmu.doStep, 0.0, 1e-3)
    assert refused(4, beam.fmu.getReal, vrs)


def test_without_the_shim_the_slave_publishes_nowhere(instantiate, tmp_path):
    instantiate("DrivingBeam", **BEAM)      # the module is loaded
    cls = getattr(sys.modules[slave_module_name("DrivingBeam")], "DrivingBeam")
    assert type(cls(instance_name="python", resources=str(tmp_path)).published).__name__ == \
        NoTable.__name__
