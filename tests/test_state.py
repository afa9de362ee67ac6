"""FMU state handling (get/set/free, serialize/deserialize) of the three FMUs, bit for bit.

The saved state must hold everything that evolves, pending inputs included: an impulse
set but not yet applied, and the contact force held over the next step.
"""
import math

import pytest

BEAM = dict(damping_ratio=0.03, base_excited=True, base_amplitude=1.0e-3,
            base_frequency=23.0, z_start=2.0e-4, zdot_start=-0.03)
CASES = {
    "DrivingBeam-lumped": ("DrivingBeam", dict(BEAM, model="lumped")),
    "DrivingBeam-euler_bernoulli": ("DrivingBeam", dict(BEAM, model="euler_bernoulli")),
    "PiezoBimorph-lumped": ("PiezoBimorph", dict(BEAM, model="lumped", voltage_start=0.2)),
    "PiezoBimorph-euler_bernoulli": ("PiezoBimorph", dict(BEAM, model="euler_bernoulli",
                                                          voltage_start=0.2)),
    "ImpactController": ("ImpactController", dict(crank_offset=1e-4, rod_length=1.5e-3)),
    "ImpactController-external_base": ("ImpactController", dict(
        crank_offset=1e-4, rod_length=1.5e-3, external_base=True, z_base_start=1e-3,
        zdot_base_start=0.02)),
}
H, N_BEFORE, N_AFTER = 7.0e-4, 25, 40


def output_names(inst):
    return [v.name for v in inst.description.modelVariables
            if v.causality in ("output", "input")]


def pending_inputs(name):
    """Inputs set just before the state is taken (not yet consumed by a doStep)."""
    if name == "ImpactController":
        return {"z_base": 1.3e-3, "a_base": 0.4}      # each drives it in one of the modes
    return {"f_contact": 0.07, "impulse": 3.0e-5}


def schedule(name, i):
    """Inputs set before step i of the recorded stretch (step 0 uses the saved inputs)."""
    if name == "ImpactController":
        return {"z_base": 2.0e-3 * math.sin(0.37 * i), "a_base": -3.0 * math.cos(0.37 * i)} \
            if i % 3 == 1 else {}
    return {5: {"f_contact": -0.05}, 11: {"f_contact": 0.0}, 17: {"impulse": -2.0e-5},
            23: {"f_contact": 0.02, "impulse": 1.0e-5}}.get(i, {})


def record(inst, name, names):
    """Outputs (and input read-backs) now and after each of N_AFTER scheduled steps."""
    rows = [(inst.time, inst.get(*names))]
    for i in range(N_AFTER):
        if schedule(name, i):
            inst.set(**schedule(name, i))
        inst.step(H)
        rows.append((inst.time, inst.get(*names)))
    return rows


def prepared(instantiate, case):
    name, params = CASES[case]
    inst = instantiate(name, **params)
    for i in range(N_BEFORE):
        if name == "ImpactController":
            inst.set(z_base=1.5e-3 * math.cos(0.5 * i), a_base=2.0 * math.sin(0.5 * i))
        elif i == 10:
            inst.set(f_contact=0.03, impulse=1e-5)
        inst.step(H)
    inst.set(**pending_inputs(name))
    return name, params, inst


@pytest.mark.parametrize("case", list(CASES))
def test_get_set_state(instantiate, case):
    name, _, inst = prepared(instantiate, case)
    names = output_names(inst)
    state = inst.get_state()
    first = record(inst, name, names)
    assert first[-1][1] != first[0][1]               # the recorded stretch did something
    inst.set_state(state)
    for var, value in pending_inputs(name).items():  # pending inputs are part of the state
        assert inst.get(var) == value
    second = record(inst, name, names)
    assert second == first                           # bit for bit (floats compared by ==)
    # the state can be set again (it is not consumed), after more steps
    inst.step(H)
    inst.set_state(state)
    assert record(inst, name, names) == first
    inst.free_state(state)


@pytest.mark.parametrize("case", list(CASES))
def test_serialize_deserialize(instantiate, case):
    name, params, inst = prepared(instantiate, case)
    names = output_names(inst)
    state = inst.get_state()
    data = inst.serialize(state)
    assert isinstance(data, bytes) and len(data) > 0
    first = record(inst, name, names)

    # into the same instance
    restored = inst.deserialize(data, state[1])
    inst.set_state(restored)
    for var, value in pending_inputs(name).items():
        assert inst.get(var) == value
    assert record(inst, name, names) == first
    inst.free_state(restored)

    # into a second, fresh instance of the same FMU with the same parameters
    fresh = instantiate(name, **params)
    fresh.step(3 * H)                                # a different history before restoring
    restored = fresh.deserialize(data, state[1])
    fresh.set_state(restored)
    for var, value in pending_inputs(name).items():
        assert fresh.get(var) == value
    assert fresh.time == state[1]
    assert record(fresh, name, names) == first
    fresh.free_state(restored)
    inst.free_state(state)


def _live_snapshots() -> int:
    import gc
    gc.collect()
    return sum(1 for o in gc.get_objects() if type(o).__name__ == "Snapshot")


@pytest.mark.parametrize("case", ["DrivingBeam-lumped", "PiezoBimorph-lumped"])
def test_get_state_into_an_earlier_state_updates_it_and_frees_the_old(instantiate, case):
    """FMI 2.0: fmi2GetFMUstate with a non-NULL *FMUstate updates that earlier state. Hosts
    that keep one state slot per FMU do so at every communication point: the state then
    holds the latest state, and the earlier ones are freed (each holds its instance)."""
    import ctypes

    from fmpy.fmi2 import fmi2FMUstate
    name, _, inst = prepared(instantiate, case)
    names = output_names(inst)
    before = _live_snapshots()
    handle = fmi2FMUstate()
    for _ in range(30):
        inst.step(H)
        assert inst._get_state(inst._component, ctypes.byref(handle)) == 0
    assert _live_snapshots() == before + 1
    first = record(inst, name, names)
    inst.set_state((handle, first[0][0]))        # the last update, not the first get
    assert record(inst, name, names) == first
    inst.free_state((handle, None))
    assert _live_snapshots() == before


def test_a_refused_state_falls_back_to_outputs_of_the_inputs_set_before_it(instantiate):
    """ContactForce publishes its outputs when read (fmi/feedthrough.py). An input set, then
    a damaged state refused by fmi2SetFMUstate: the FMU is unchanged, so its outputs are
    those of the input set, not of the input before."""
    import json

    from piezofmu.cosim.instance import FmuError

    def made():
        inst = instantiate("ContactForce")
        inst.set(z_lower=0.0, z_upper=1e-3)
        inst.step(1e-3)
        return inst
    inst = made()
    saved = inst.get_state()
    raw = bytes(inst.serialize(saved))
    *head, body = raw.split(b"\n", 2)
    state = json.loads(body)
    del state["slave"]["latched"]                  # its slave state cannot be restored
    damaged = inst.deserialize(b"\n".join([*head, json.dumps(state).encode()]), saved[1])
    names = ("f_upper", "penetration")
    before = inst.get(*names)
    inst.set(z_lower=2e-3)                         # the lower tip moves: the outputs change
    with pytest.raises(FmuError, match="cannot be restored"):
        inst.set_state(damaged)
    reference = made()
    reference.set(z_lower=2e-3)
    assert reference.get(*names) != before
    assert inst.get(*names) == reference.get(*names)
