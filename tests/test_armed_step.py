"""The armed repeated step: after a beam's step of a length whose
integrals it has made, the status shim steps that length itself (fmu_sources/shim/
status_shim.c, piezofmu/fmi/beam_slave.py) until any other call hands the state back.

It must be invisible but for the time: the same outputs, ledger and saved states, bit for
bit, as when the slave makes every step, whatever calls come between the steps.
"""
import ctypes
import struct
import sys

import pytest
from fmpy.fmi2 import fmi2FMUstate
from test_fmu_direct_calls import DO_STEP_STATUS, LAST_SUCCESSFUL_TIME, TERMINATED, Host
from test_long_runs import BOUNCE, _assert_same_files, _assert_same_run, _kill_when

from piezofmu.cosim.instance import FmuInstance
from piezofmu.fmi import shim
from piezofmu.packaging.build import PREBUILT_SHIM, bundled_package_name, slave_module_name
from piezofmu.physics.terms import term_count
from piezofmu.run.config import load_config
from piezofmu.run.result import open_result
from piezofmu.run.simulation import simulate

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


@pytest.mark.parametrize("name", BEAMS)
def test_a_step_where_omega_t_overflows_is_refused_as_unarmed(fmu_dir, name, monkeypatch):
    """Omega t not finite: the slave's math.sin refuses the step (fmi2Error, the FMU in
    state error); libm's sin would give NaN with fmi2OK, then fmi2Fatal at the hand-back."""
    armed_host, unarmed_host = host_pair(fmu_dir, name, monkeypatch)

    def transcript(host):
        out = [host.initialize(**BEAM)] + [host.step(k * H, H) for k in range(5)]
        mass = (ctypes.c_uint * 1)(host.vr["mass"])
        return out + [host.step(1e307, H), host.call("fmi2GetReal", mass, 1,
                                                     (ctypes.c_double * 1)()),
                      host.step(5 * H, H), host.statuses()]
    try:
        armed = transcript(armed_host)
        assert transcript(unarmed_host) == armed
        assert armed[6][0] == 3 and "math domain error" in armed[6][1][0][2]
    finally:
        armed_host.free()
        unarmed_host.free()


@pytest.mark.parametrize("name", BEAMS)
def test_a_refused_state_of_other_parameters_leaves_the_shim_armable(fmu_dir, name,
                                                                      monkeypatch):
    """fmi2SetFMUstate of a serialized state with other parameters builds their model
    first; when the state is then refused the instance keeps its own model, and the shim
    must arm for that one again (not for the model built and dropped)."""
    inst = FmuInstance(fmu_dir / f"{name}.fmu", name, BEAM)
    other = FmuInstance(fmu_dir / f"{name}.fmu", f"{name}_other",
                        {**BEAM, "base_amplitude": 2e-3})
    slave_class = getattr(sys.modules[slave_module_name(name)], name)
    foreign = other.fmu.serializeFMUstate(other.fmu.getFMUstate())
    original, refused = slave_class.restore_slave_state, []

    def refuse_first(slave, state):       # the foreign state, after its model was built
        if not refused:
            refused.append(state)
            raise KeyError("x")
        return original(slave, state)     # the rollback's own state
    try:
        for k in range(5):
            inst.fmu.doStep(k * H, H)
        monkeypatch.setattr(slave_class, "restore_slave_state", refuse_first)
        state = inst.fmu.deSerializeFMUstate(foreign)
        with pytest.raises(Exception, match="fmi2SetFMUstate"):
            inst.fmu.setFMUstate(state)
        assert refused
        monkeypatch.setattr(slave_class, "restore_slave_state", original)
        calls = slave_calls(name, monkeypatch)
        for k in range(5, 25):
            inst.fmu.doStep(k * H, H)
        assert calls == [5 * H]        # the first step arms the shim again, it makes the rest
    finally:
        inst.close()
        other.close()


# --- every FMI call while armed, against the same call unarmed ----------------------------

def unarmed(monkeypatch):
    """Make the build's slaves made from now on never arm their shim (the reference)."""
    beam_slave = sys.modules[f"{bundled_package_name()}.fmi.beam_slave"]
    monkeypatch.setattr(beam_slave, "armed_step", lambda slave: None)


def host_pair(fmu_dir, name, monkeypatch):
    """(an armed Host, an unarmed one) of ``name`` (test_fmu_direct_calls' Host)."""
    armed = Host(fmu_dir / f"{name}.fmu", name, f"{name}_host")
    unarmed(monkeypatch)
    return armed, Host(fmu_dir / f"{name}.fmu", name, f"{name}_host")


def bits(values) -> list:
    return [float(v).hex() for v in values]


def every_call_between_steps(host) -> list:
    """Every FMI call of a co-simulation FMU, each after a few repeated steps (armed, on an
    armed host) and followed by more: the transcript of statuses, messages, outputs read
    (their bits), fmi2LastSuccessfulTime and fmi2Terminated, and the bytes of a saved
    state."""
    transcript = [host.initialize(**BEAM)]
    clock = [0.0]
    c_uint, c_int, c_double, byref = ctypes.c_uint, ctypes.c_int, ctypes.c_double, ctypes.byref

    def steps(count=3, h=H):
        for _ in range(count):
            transcript.append(host.step(clock[0], h))
            clock[0] += h
        transcript.extend([bits(host.outputs_now()), host.statuses()])

    def refs(*names):
        return (c_uint * len(names))(*(host.vr[n] for n in names)), len(names)

    def serialized(state):
        size = ctypes.c_size_t()
        transcript.append(host.call("fmi2SerializedFMUstateSize", state, byref(size)))
        data = (ctypes.c_char * size.value)()
        transcript.append(host.call("fmi2SerializeFMUstate", state, data, size))
        return data, size

    steps()
    real, flag, text = (c_double * 2)(), (c_int * 2)(), (ctypes.c_char_p * 2)()
    calls = [
        ("fmi2GetReal", *refs("z", "work_base"), real),            # served by the table
        ("fmi2GetReal", *refs("mass", "f_contact"), real),         # not served
        ("fmi2GetBoolean", *refs("base_excited"), flag),
        ("fmi2GetString", *refs("model"), text),
        ("fmi2GetInteger", *refs("error_flag"), flag),            # no Integer: an error
        ("fmi2SetReal", *refs("f_contact"), (c_double * 1)(1e-3)),
        ("fmi2SetReal", *refs("mass"), (c_double * 1)(1.0)),        # refused: fixed
        ("fmi2SetBoolean", *refs("base_excited"), (c_int * 1)(0)),
        ("fmi2SetString", *refs("model"), (ctypes.c_char_p * 1)(b"modal")),
        ("fmi2SetInteger", *refs("error_flag"), (c_int * 1)(1)),
        ("fmi2GetDirectionalDerivative", *refs("z"), *refs("f_contact"),
         (c_double * 1)(1.0), real),
        ("fmi2SetRealInputDerivatives", *refs("f_contact"), (c_int * 1)(1),
         (c_double * 1)(2e-3)),
        ("fmi2GetRealOutputDerivatives", *refs("z", "zdot"), (c_int * 2)(1, 1), real),
        ("fmi2GetStatus", DO_STEP_STATUS, flag),
        ("fmi2GetRealStatus", LAST_SUCCESSFUL_TIME, real),
        ("fmi2GetRealStatus", DO_STEP_STATUS, real),
        ("fmi2GetIntegerStatus", DO_STEP_STATUS, flag),
        ("fmi2GetBooleanStatus", TERMINATED, flag),
        ("fmi2GetBooleanStatus", DO_STEP_STATUS, flag),
        ("fmi2GetStringStatus", DO_STEP_STATUS, text),
        ("fmi2SetDebugLogging", 1, 0, None),
        ("fmi2CancelStep",),
    ]
    for function, *args in calls:
        transcript.append(host.call(function, *args))
        transcript.append(bits(real) if function.startswith("fmi2Get") and args[-1] is real
                          else None)
        steps()
    # states: saved while armed, serialized, restored, freed; steps of other lengths, NaN
    state, got = host.get_state()
    transcript.append(got)
    steps()
    data, size = serialized(state)
    transcript.append(bytes(data))
    steps()
    copy = fmi2FMUstate()
    transcript.append(host.call("fmi2DeSerializeFMUstate", data, size, byref(copy)))
    transcript.append(host.call("fmi2SetFMUstate", copy))
    clock[0] = 3 * H * (len(calls) + 1)
    steps()
    for extra in (copy, state):
        transcript.append(host.call("fmi2FreeFMUstate", byref(extra)))
    steps(2, 2 * H)
    steps()
    transcript.append(host.step(float("nan"), H))
    transcript.append(host.step(clock[0], float("nan")))
    steps()
    saved, got = host.get_state()
    transcript.extend([got, bytes(serialized(saved)[0])])
    transcript.append(host.call("fmi2FreeFMUstate", byref(saved)))
    transcript += [host.call("fmi2Terminate"), host.step(clock[0], H), host.statuses(),
                   bits(host.outputs_now())]
    transcript += [host.call("fmi2Reset"), host.statuses(), host.initialize(**BEAM)]
    clock[0] = 0.0
    steps(5)
    return transcript


@pytest.mark.parametrize("name", BEAMS)
def test_every_call_while_armed_gives_what_it_gives_unarmed(fmu_dir, name, monkeypatch):
    armed_host, unarmed_host = host_pair(fmu_dir, name, monkeypatch)
    calls = slave_calls(name, monkeypatch)
    try:
        armed = every_call_between_steps(armed_host)
        by_slave = len(calls)
        assert every_call_between_steps(unarmed_host) == armed
        assert by_slave < len(calls) - by_slave - 50    # the shim made most armed steps
    finally:
        armed_host.free()
        unarmed_host.free()


def diverging(host) -> list:
    """Steps under forces that overflow the state to inf, then to NaN, then under no force
    (held: the shim's armed steps carry inf and NaN on): statuses, messages, every
    output's bytes after each step and the bytes of the saved state at the end."""
    transcript = [host.initialize(**BEAM)]
    force = (ctypes.c_uint * 1)(host.vr["f_contact"])
    t = 0.0
    for value in (0.0, 1e300, 1.7e308, -1.7e308, 1.7e308, 0.0):
        transcript.append(host.call("fmi2SetReal", force, 1, (ctypes.c_double * 1)(value)))
        for _ in range(8):
            transcript.append(host.step(t, H))
            t += H
            transcript.append([struct.pack("<d", v) for v in host.outputs_now()])
        transcript.append(host.statuses())
    state, got = host.get_state()
    size = ctypes.c_size_t()
    transcript += [got, host.call("fmi2SerializedFMUstateSize", state, ctypes.byref(size))]
    data = (ctypes.c_char * size.value)()
    transcript += [host.call("fmi2SerializeFMUstate", state, data, size), bytes(data),
                   host.call("fmi2FreeFMUstate", ctypes.byref(state))]
    return transcript


@pytest.mark.parametrize("name", BEAMS)
def test_a_diverged_state_gives_what_it_gives_unarmed(fmu_dir, name, monkeypatch):
    armed_host, unarmed_host = host_pair(fmu_dir, name, monkeypatch)
    try:
        armed = diverging(armed_host)
        assert diverging(unarmed_host) == armed
        z, zdot = (struct.unpack("<d", value)[0] for value in armed[-7][:2])
        assert z != z and zdot != zdot      # NaN for good, though the force is 0 again
    finally:
        armed_host.free()
        unarmed_host.free()


# --- a checkpoint in the middle of an armed stretch ------------------------------------------

def test_a_checkpoint_in_an_armed_stretch_resumes_to_the_same_bytes(fmu_dir, tmp_path,
                                                                   monkeypatch):
    """Model I's checkpoint at 0.1 s falls among repeated steps that the shims of both beams
    make (the state it saves is handed back by them): killed after it and resumed, the run
    equals the uninterrupted one byte for byte."""
    overrides = {"simulation.stop_time_s": 0.3, "output.checkpoint_interval_s": 0.1,
                 "output.checkpoint_wall_s": 0.0, "output.format": "both"}
    out = tmp_path / "killed"
    saved = _kill_when(BOUNCE, overrides, out, fmu_dir, lambda saved, _: saved["time"] > 0.05)
    assert saved["time"] == pytest.approx(0.1)
    steps = {name: [] for name in BEAMS}
    for name in BEAMS:                                                      # the modules
        FmuInstance(fmu_dir / f"{name}.fmu", name, BEAM).close()
    for name, made in steps.items():
        slave_class = getattr(sys.modules[slave_module_name(name)], name)
        monkeypatch.setattr(slave_class, "do_step", lambda self, t, h, made=made, original=(
            slave_class.do_step): made.append(t) or original(self, t, h))
    reference_dir = tmp_path / "uninterrupted"
    reference = simulate(load_config(BOUNCE, overrides), reference_dir, fmu_dir,
                         progress=False)
    for made in steps.values():     # no step of the slave's within 2 ms before the checkpoint
        assert made and not [t for t in made if saved["time"] - 2e-3 <= t < saved["time"]]
    _assert_same_run(open_result(out), reference)
    _assert_same_files(out, reference_dir)


@pytest.mark.parametrize("name", BEAMS)
def test_a_set_of_the_held_force_keeps_the_shim_armed(fmu_dir, name, monkeypatch):
    """A host that sets f_contact before every step (libcosim sets its connected inputs at
    every step): to the value held, the shim stays armed and makes the steps; to another
    value, the slave makes the next step (and arms again with it), with the same outputs
    as an instance whose slave makes every step."""
    armed, unarmed_inst = FmuInstance(fmu_dir / f"{name}.fmu", name, BEAM), None
    calls = slave_calls(name, monkeypatch)
    unarmed(monkeypatch)
    unarmed_inst = FmuInstance(fmu_dir / f"{name}.fmu", f"{name}_unarmed", BEAM)
    try:
        runs = []
        for inst in (armed, unarmed_inst):
            force, z = [inst.vr("f_contact")], []
            for k in range(40):
                inst.fmu.setReal(force, [0.0 if k < 20 else 1e-3])
                inst.fmu.doStep(k * H, H)
                z.append(bits(inst.fmu.getReal([inst.vr("z"), inst.vr("work_contact")])))
            runs.append(z)
            if inst is armed:
                # the first two steps (the second arms), and the step after the force
                # changed (it arms again: the length's integrals are made)
                assert calls == [0.0, H, 20 * H]
        assert runs[0] == runs[1]
    finally:
        armed.close()
        unarmed_inst.close()
