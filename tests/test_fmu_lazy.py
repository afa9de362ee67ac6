"""The beams' lazy work and the fast FMU-state path give the numbers of the eager ones.

A step computes Phi(h) y only; its energy integrals are added to the ledger when it is
read, at the next step or at a saved state, and so are the ledger outputs of a new length. A
state saved by an instance in stepComplete is a Snapshot that the same instance restores
without checks; in any other instance, or after the instance restored a serialized state,
it takes the reference path. Each test compares a run that reads, saves and rolls back
often with one that does not, bit for bit, or checks the reference path's message.
"""
import json

import numpy as np
import pytest

from piezofmu.cosim.instance import FmuError
from piezofmu.fmi.beam_slave import driving_beam_from, piezo_bimorph_from
from piezofmu.fmi.variables import DRIVING_BEAM, PIEZO_BIMORPH, FMUS

# the impact-rich run of issue 13 (benchmarks/impact_rich.toml)
PARAMETERS = {
    "DrivingBeam": dict(mass=2e-3, stiffness=12.0, damping_ratio=0.02, base_amplitude=4e-3,
                        base_frequency=14.0, z_start=1e-3),
    "PiezoBimorph": dict(mass=1e-3, stiffness=400.0, damping_ratio=0.01, coupling=1e-4,
                         capacitance=20e-9, resistance=5e4, base_amplitude=4e-3,
                         base_frequency=14.0, base_excited=True, zdot_start=0.05),
}
H = 1e-3
STEPS = 60


def outputs(inst):
    return [v.name for v in inst.description.modelVariables
            if v.causality == "output" and v.type == "Real"]


def inputs_before(i) -> dict:
    """The scripted inputs before step i (impacts: an impulse, a contact force)."""
    return {7: {"impulse": 2e-5}, 20: {"f_contact": 0.03}, 33: {"f_contact": 0.0},
            41: {"impulse": -1e-5, "f_contact": -0.01}}.get(i, {})


def length(i) -> float:
    """Repeated lengths and, every fifth step, one not used before."""
    return H * (1 + 1e-9 * i) if i % 5 == 4 else (H if i % 2 else 3.7e-4)


def run(inst, busy: bool = False, eager: bool = False) -> dict:
    """The scripted steps: {step index: all outputs read after it} (-1: at the end).
    ``busy``: between the steps, reads of all outputs (every fourth step), reads of z and
    zdot alone, event-location trials (save, a new length, read z, roll back) and a state
    serialized and set again; ``eager``: all outputs read after every step."""
    tips, rows = [inst.vr("z"), inst.vr("zdot")], {}
    for i in range(STEPS):
        if inputs_before(i):
            inst.set(**inputs_before(i))
        if busy and i % 4 == 1:
            saved = inst.get_state()
            inst.step(H * (1 + 3e-9 * i))
            inst.fmu.getReal(tips)
            inst.set_state(saved)
            inst.free_state(saved)
        if busy and i % 9 == 3:
            saved = inst.get_state()
            restored = inst.deserialize(inst.serialize(saved), saved[1])
            inst.set_state(restored)
            inst.free_state(restored)
            inst.free_state(saved)
        inst.step(length(i))
        if eager or (busy and i % 4 == 2):
            rows[i] = inst.get(*outputs(inst))
        elif busy and i % 4 == 3:
            inst.fmu.getReal(tips)
    rows[-1] = inst.get(*outputs(inst))
    return rows


@pytest.mark.parametrize("name", list(PARAMETERS))
def test_outputs_do_not_depend_on_reads_states_or_trials(instantiate, name):
    quiet, busy, eager = (instantiate(name, **PARAMETERS[name]) for _ in range(3))
    stored = quiet.get("energy_stored")
    final = run(quiet)[-1]
    every = run(eager, eager=True)
    some = run(busy, busy=True)
    assert every[-1] == final and some[-1] == final                  # bit for bit
    assert len(some) > 10 and all(some[i] == every[i] for i in some)
    # and the ledger is the physics: it closes (work in = stored change + losses)
    final = dict(zip(outputs(quiet), final))
    work = final["work_base"] + final["work_contact"]
    spent = (final["energy_stored"] - stored + final["energy_dissipated"]
             + final.get("energy", 0.0))
    assert abs(work - spent) <= 1e-9 * max(abs(work), abs(spent))
    assert final["work_contact"] != 0.0 and final["energy_dissipated"] > 0.0


def _values(variables, **values):
    out = {v.name: v.start for v in variables if v.causality == "parameter"}
    out.update(values)
    return out


def piezo():
    values = {k: v for k, v in PARAMETERS["PiezoBimorph"].items() if not k.endswith("start")}
    sub = piezo_bimorph_from(_values(PIEZO_BIMORPH, **values))
    sub.set_initial(0.0, 1e-3, 0.0, 0.1)
    return sub


def test_rolled_back_lengths_compute_no_integrals():
    trials, quiet = piezo(), piezo()
    for sub in (trials, quiet):
        sub.step(3.7e-4)               # its integrals are pending in the snapshots below
    for k in range(5):
        snapshot = trials.snapshot()
        trials.step(H * (1 + 1e-9 * k), force=0.01)
        assert trials.z != quiet.z
        trials.restore(snapshot)
    for sub in (trials, quiet):
        sub.step(H, force=0.01)
        sub.apply_impulse(1e-5)
        sub.step(H)
    made = {h: grams is not None for h, (_, grams) in trials.lti._steps.items()}
    assert made == {3.7e-4: True, **{H * (1 + 1e-9 * k): False for k in range(5)}, H: True}
    assert trials.ledger == quiet.ledger and trials.x.tobytes() == quiet.x.tobytes()


def test_alternating_lengths_add_their_integrals_at_the_step():
    """A length whose Gram matrices were made before adds its integrals at once, even when
    another length came between (predict_events alternates the grid step and an event's):
    nothing pends, and the ledger has the bits of a beam read after every step."""
    alternating, read = piezo(), piezo()
    lengths = (H, 3.7e-4, H, 3.7e-4, 6.1e-4, H)
    for i, h in enumerate(lengths):
        pending = alternating.step(h, force=0.01)
        read.step(h, force=0.01)
        read.ledger                    # settled at once after every step
        assert pending == alternating.integrals_pending == (h not in lengths[:i])
    assert alternating.ledger == read.ledger and alternating.x.tobytes() == read.x.tobytes()


def test_a_snapshot_keeps_its_pending_step_while_other_branches_step():
    """Snapshots share arrays with the live state: a branch stepped from one snapshot must
    not change the pending step another snapshot holds (its force, its generator)."""
    sub, straight = piezo(), piezo()
    first = sub.snapshot()
    sub.step(1.1e-3, force=0.02)                 # a new length: its integrals pend
    second = sub.snapshot()
    sub.restore(first)
    sub.step(1.2e-3, force=-0.05)                # another branch from the first snapshot
    sub.restore(second)
    straight.step(1.1e-3, force=0.02)
    assert sub.ledger == straight.ledger and sub.x.tobytes() == straight.x.tobytes()


def test_a_subsystem_state_includes_its_pending_integrals():
    sub = piezo()
    sub.step(H, force=0.02)
    saved = sub.get_state()            # the pending step's integrals are in its ledger
    assert sub._pending is not None    # ... without settling the live ledger
    fresh = piezo()
    fresh.set_state(saved)
    assert fresh.ledger == sub.ledger and fresh.ledger["energy_harvested"] > 0.0
    driving = driving_beam_from(_values(DRIVING_BEAM, mass=2e-3, stiffness=12.0))
    driving.set_initial(0.0, 1e-3, 0.0)
    with pytest.raises(ValueError, match="read-only"):
        driving.x[0] = 1.0             # a snapshot may hold the state: never written


def test_a_snapshot_in_another_instance_takes_the_reference_path(instantiate):
    params = PARAMETERS["PiezoBimorph"]
    first = instantiate("PiezoBimorph", **params)
    first.step(H)
    first.set(impulse=1e-5)
    saved = first.get_state()
    same = instantiate("PiezoBimorph", **params)
    other = instantiate("PiezoBimorph", **{**params, "stiffness": 900.0})
    for inst in (same, other):               # the state of another instance: checked,
        inst.set_state(saved)                # the model rebuilt where parameters differ
    rows = [run(inst, eager=True) for inst in (first, same, other)]
    assert rows[0] == rows[1] == rows[2]
    beam = instantiate("DrivingBeam", **PARAMETERS["DrivingBeam"])
    with pytest.raises(FmuError, match="the state belongs to 'PiezoBimorph/"):
        beam.set_state(saved)
    first.free_state(saved)


def test_a_snapshot_of_an_older_model_takes_the_reference_path(instantiate):
    inst = instantiate("DrivingBeam", **PARAMETERS["DrivingBeam"])
    inst.step(H)
    old = inst.get_state()
    expected = run(inst, eager=True)
    # a serialized state restored: the physics may have been rebuilt (a new model)
    restored = inst.deserialize(inst.serialize(old), old[1])
    inst.set_state(restored)
    inst.step(2 * H)
    inst.set_state(old)
    assert run(inst, eager=True) == expected
    # ... and it was: a state of a stiffer beam rebuilds the model; the old snapshot then
    # brings its own model's parameters back through the reference path
    stiff = instantiate("DrivingBeam", **{**PARAMETERS["DrivingBeam"], "stiffness": 40.0})
    stiff.step(H)
    foreign = inst.deserialize(stiff.serialize(stiff.get_state()), H)
    inst.set_state(foreign)
    stiffer = run(inst, eager=True)
    inst.set_state(old)
    assert run(inst, eager=True) == expected != stiffer
    for state in (old, restored, foreign):
        inst.free_state(state)


@pytest.mark.parametrize("name", list(FMUS))
def test_a_serialized_snapshot_is_the_reference_form(instantiate, name):
    """The bytes of a saved state hold its outputs and its ledger, as published when read."""
    inst = instantiate(name, **PARAMETERS.get(name, {}))
    for _ in range(3):
        inst.step(H)
    names = outputs(inst)
    state = inst.get_state()
    read = dict(zip(names, inst.get(*names) if len(names) > 1 else [inst.get(*names)]))
    body = json.loads(bytes(inst.serialize(state)).split(b"\n", 2)[2])
    assert body["format"] == 1 and body["fmu"].startswith(f"{name}/")
    assert body["phase"] == "stepComplete"
    assert {n: body["values"][n] for n in names} == read
    if name in PARAMETERS:
        ledger = body["slave"]["ledger"]
        assert (ledger["work_base"], ledger["energy_dissipated"]) == (
            read["work_base"], read["energy_dissipated"])
        assert np.isfinite(body["slave"]["x"]).all() and body["slave"]["time"] == 3 * H
    inst.free_state(state)


@pytest.mark.parametrize("external", [False, True])
def test_the_base_outputs_at_the_start_do_not_depend_on_base_excited(instantiate, fmu_dir,
                                                                      external):
    """InitialUnknowns: z_base and zdot_base name the base motion's parameters, not
    base_excited (the beams output the base motion whether or not the clamp follows it)."""
    from fmpy import read_model_description
    base = dict(external_base=external, z_base_start=2e-4, zdot_base_start=-0.01,
                base_amplitude=1e-3, base_frequency=20.0)
    values = [instantiate("DrivingBeam", start_time=0.01, base_excited=excited, **base).get(
        "z_base", "zdot_base") for excited in (False, True)]
    assert values[0] == values[1] and values[0][1] != 0.0
    initial = {u.variable.name: {v.name for v in u.dependencies or ()} for u in
               read_model_description(str(fmu_dir / "DrivingBeam.fmu")).initialUnknowns}
    assert initial["z_base"] == {"base_amplitude", "base_frequency", "external_base",
                                 "z_base_start"}
    assert "base_excited" not in initial["zdot_base"]


def _slave(inst):
    """The Python slave object of an instance (pythonfmu runs it in this process)."""
    import gc
    return next(o for o in gc.get_objects() if type(o).__name__ == inst.description.modelName
                and getattr(o, "instance_name", None) == inst.name)


def test_a_state_saved_after_a_new_length_keeps_its_integrals_pending(instantiate):
    """fmi2GetFMUstate does not make the Gram part of the last step's new length: the
    snapshot carries the pending step; its ledger outputs, read after a restore or in its
    serialized form, and the run from it have the bits of a run that never saved."""
    params, ledger = PARAMETERS["PiezoBimorph"], ["energy", "work_base", "work_contact"]
    quiet, saving = (instantiate("PiezoBimorph", **params) for _ in range(2))
    new = 1.234e-3
    for inst in (quiet, saving):
        inst.step(H)
        inst.get(*ledger)
        inst.set(f_contact=0.02)
        inst.step(new)
    saved = saving.get_state()
    sub = _slave(saving).core.model
    assert sub.integrals_pending and sub.lti._steps[new][1] is None     # not made
    body = json.loads(bytes(saving.serialize(saved)).split(b"\n", 2)[2])
    expected = quiet.get(*ledger)
    assert [body["values"][n] for n in ledger] == expected
    saving.step(H)                          # makes the Gram part; then back
    saving.set_state(saved)
    assert saving.get(*ledger) == expected
    saving.set_state(saved)
    assert run(saving) == run(quiet)
    saving.free_state(saved)
