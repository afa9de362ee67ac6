"""The armed repeated step: after a beam's step of a length whose
integrals it has made, the status shim steps that length itself (fmu_sources/shim/
status_shim.c, piezofmu/fmi/beam_slave.py) until any other call hands the state back.

It must be invisible but for the time: the same outputs, ledger and saved states, bit for
bit, as when the slave makes every step, whatever calls come between the steps.
"""
import ctypes
import sys

import pytest

from piezofmu.cosim.instance import FmuInstance
from piezofmu.fmi import shim
from piezofmu.packaging.build import PREBUILT_SHIM, bundled_package_name, slave_module_name
from piezofmu.physics.terms import term_count

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="the shim is Linux only")
BEAM = dict(base_amplitude=1e-3, base_frequency=12.5, zdot_start=0.05)
H = 1e-3
BEAMS = ("DrivingBeam", "PiezoBimorph")


def outputs_of(inst):
    names = [v.name for v in inst.description.modelVariables
             if v.causality == "output" and v.type == "Real"]
    return tuple(inst.fmu.getReal([inst.vr(n) for n in names]))


def run(fmu_dir, name, between):
    """300 steps of H, ``between(inst, k)`` before the k-th: every step's outputs, the
    serialized state at the end and the outputs read after it."""
    inst = FmuInstance(fmu_dir / f"{name}.fmu", name, BEAM)
    try:
        rows, t = [], 0.0
        for k in range(300):
            between(inst, k)
            inst.fmu.doStep(t, H)
            t += H
            rows.append(outputs_of(inst))
        state = inst.get_state()
        data = inst.serialize(state)
        inst.free_state(state)
        return rows, data, outputs_of(inst)
    finally:
        inst.close()


def nothing(inst, k):
    pass


def python_steps(inst, k):
    """A set of an input before every step: the slave makes each step."""
    inst.fmu.setReal([inst.vr("f_contact")], [0.0])


def mixed(inst, k):
    """Saved states (read-only calls), an impulse, a rollback and a set now and then."""
    if k % 11 == 5:
        inst.free_state(inst.get_state())
    if k % 7 == 3:
        python_steps(inst, k)
    if k == 150:
        inst.fmu.setReal([inst.vr("impulse")], [1e-4])
    if k == 200:
        mixed.saved = inst.get_state()
    if k == 230:   # back to the state of step 200, then steps 200.. again from there
        inst.set_state(mixed.saved)
        inst.free_state(mixed.saved)


def slave_calls(name, monkeypatch) -> list:
    """The times of the slave's own do_step calls of the build of ``name``, recorded."""
    slave_class = getattr(sys.modules[slave_module_name(name)], name)
    calls, original = [], slave_class.do_step
    monkeypatch.setattr(slave_class, "do_step",
                        lambda self, t, h: calls.append(t) or original(self, t, h))
    return calls


@pytest.mark.parametrize("name", BEAMS)
def test_the_shim_makes_the_repeated_steps(fmu_dir, name, monkeypatch):
    inst = FmuInstance(fmu_dir / f"{name}.fmu", name, BEAM)
    calls = slave_calls(name, monkeypatch)
    try:
        z = []
        for k in range(50):
            inst.fmu.doStep(k * H, H)
            z.append(inst.fmu.getReal([inst.vr("z")])[0])
        # the slave made the first two steps (the first of a new length, whose integrals
        # wait; the second makes them and arms the shim), the shim the rest
        assert calls == [0.0, H]
        assert len(set(z)) == 50
        inst.fmu.doStep(50 * H, 2 * H)   # another length: the slave's again
        assert calls == [0.0, H, 50 * H]
    finally:
        inst.close()


@pytest.mark.parametrize("name", BEAMS)
def test_armed_steps_give_the_bits_of_the_slaves_steps(fmu_dir, name):
    armed = run(fmu_dir, name, nothing)
    assert run(fmu_dir, name, python_steps) == armed


@pytest.mark.parametrize("name", BEAMS)
def test_calls_between_armed_steps_see_and_keep_the_bits(fmu_dir, name):
    def rollback_by_python(inst, k):
        mixed(inst, k)
        python_steps(inst, k)
    assert run(fmu_dir, name, mixed) == run(fmu_dir, name, rollback_by_python)


def test_a_model_too_large_for_the_shim_is_never_armed(fmu_dir, monkeypatch):
    """A table of sums with one term more than the shim's Armed holds: every step is the
    slave's, with the same outputs as when armed."""
    name = "DrivingBeam"
    armed = run(fmu_dir, name, nothing)
    FmuInstance(fmu_dir / f"{name}.fmu", name, BEAM).close()      # the build's modules
    subsystem = sys.modules[f"{bundled_package_name()}.physics.subsystem"].BeamSubsystem
    original = subsystem.output_sums

    def padded(self):       # + 0.0 to a power >= 0: the same values
        sums, picks = original(self)
        padding = [(3, 0, 0, 0.0)] * (shim.MAX_TERMS + 1 - term_count(sums))
        return sums[:-1] + [sums[-1] + padding], picks
    monkeypatch.setattr(subsystem, "output_sums", padded)
    calls = slave_calls(name, monkeypatch)
    assert run(fmu_dir, name, nothing) == armed
    assert len(calls) == 300


def test_the_bounds_are_the_shims():
    """``fits`` at each of the Armed struct's sizes, and the sizes' check of the layouts."""
    one = [[(3, 0, 0, 0.0)]]
    assert shim.fits(shim.MAX_N, shim.MAX_FORMS, one * shim.MAX_ENTRIES, shim.MAX_ENTRIES)
    assert not shim.fits(shim.MAX_N + 1, 1, one, 1)
    assert not shim.fits(6, shim.MAX_FORMS + 1, one, 1)
    assert not shim.fits(6, 1, one * (shim.MAX_ENTRIES + 1), 1)
    assert not shim.fits(6, 1, one, shim.MAX_ENTRIES + 1)
    assert shim.fits(6, 1, [one[0] * shim.MAX_TERMS], 1)
    assert not shim.fits(6, 1, [one[0] * (shim.MAX_TERMS + 1)], 1)
    library = ctypes.CDLL(str(PREBUILT_SHIM))
    layouts = library.piezofmu_layouts
    layouts.restype, layouts.argtypes = ctypes.c_int, (ctypes.c_size_t,) * 3
    sizes = [ctypes.sizeof(shim._LtiCall), ctypes.sizeof(shim.Term), ctypes.sizeof(shim.Armed)]
    assert layouts(*sizes) == 1
    for k in range(3):
        other = list(sizes)
        other[k] += 8
        assert layouts(*other) == 0
