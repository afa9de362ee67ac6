"""FMI 2.0 co-simulation conformance of every FMU in ``FMUS``: the calling sequence (every
call, legal and illegal, in each state of section 4.2.4), the rules for setting variables,
NaN, unknown value references, and states restored in a fresh process.

The statuses are the FMU binary's (the shim on Linux), read through fmpy's raw calls:
fmpy raises FMICallException with the status for anything worse than fmi2Warning.
"""
import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy import calloc, free

from piezofmu.cosim.library import _unzipped
from piezofmu.fmi.variables import FMUS

ROOT = Path(__file__).resolve().parent.parent
OK, ERROR = 0, 3
H = 1.0e-3
STATES = ("instantiated", "initializationMode", "stepComplete", "terminated", "error")


def _bad_parameter(name):
    """A Real parameter and a value just below its declared min (rejected at init)."""
    var = next(v for v in FMUS[name] if v.causality == "parameter" and v.kind == "Real"
               and v.min is not None)
    return var.name, math.nextafter(var.min, -math.inf)


class Raw:
    """One instance of an FMU driven by raw FMI calls; ``call`` returns the status."""

    def __init__(self, fmu: Path, name: str):
        self.md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.var = {v.name: v for v in self.md.modelVariables}
        self.messages = []
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=_unzipped(fmu),
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=f"conformance_{name}")
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=False)
        self.name = name

    def _log(self, env, instance, status, category, message):
        self.messages.append((status, message.decode("utf-8", "replace")))

    def call(self, method, *args, **kwargs):
        """Status of ``fmu.method(*args)`` (0 OK ... 4 fatal)."""
        try:
            getattr(self.fmu, method)(*args, **kwargs)
        except FMICallException as error:
            return error.status
        return OK

    def names(self, causality, kind="Real"):
        return [v.name for v in self.md.modelVariables
                if v.causality == causality and v.type == kind]

    def to(self, state):
        """Bring the instance to ``state`` (one of STATES) by legal calls."""
        if state == "instantiated":
            return self
        assert self.call("setupExperiment", startTime=0.0) == OK
        if state == "error":
            parameter, value = _bad_parameter(self.name)
            assert self.call("setReal", [self.vr[parameter]], [value]) == OK
        assert self.call("enterInitializationMode") == OK
        if state == "initializationMode":
            return self
        status = self.call("exitInitializationMode")
        assert status == (ERROR if state == "error" else OK), self.messages
        if state == "terminated":
            assert self.call("terminate") == OK
        return self

    def close(self):
        self.fmu.fmi2FreeInstance(self.fmu.component)


@pytest.fixture
def raw(fmu_dir):
    made = []

    def make(name, state="instantiated"):
        made.append(Raw(fmu_dir / f"{name}.fmu", name))
        return made[-1].to(state)

    yield make
    for instance in made:
        instance.close()


def _first(instance, causality, kind="Real"):
    names = instance.names(causality, kind)
    return names[0] if names else None


#: call -> (how to make it on an instance, the states FMI 2.0 allows it in)
def _calls(r):
    param, output, real_input = _first(r, "parameter"), _first(r, "output"), _first(r, "input")
    out_vr = [r.vr[output]] if output else [r.vr[_first(r, "output", "Boolean")]]
    get = "getReal" if output else "getBoolean"
    calls = {
        "setupExperiment": (lambda: r.call("setupExperiment", startTime=0.0), ("instantiated",)),
        "enterInitializationMode": (lambda: r.call("enterInitializationMode"),
                                    ("instantiated",)),
        "exitInitializationMode": (lambda: r.call("exitInitializationMode"),
                                   ("initializationMode",)),
        "doStep": (lambda: r.call("doStep", 0.0, H), ("stepComplete",)),
        "terminate": (lambda: r.call("terminate"), ("stepComplete",)),
        "getOutput": (lambda: r.call(get, out_vr),
                      ("initializationMode", "stepComplete", "terminated", "error")),
        "setParameter": (lambda: r.call("setReal", [r.vr[param]], [float(r.var[param].start)]),
                         ("instantiated", "initializationMode")),
        "setOutput": (lambda: r.call("setReal" if output else "setBoolean", out_vr,
                                     [0.0] if output else [False]), ()),
        "setErrorFlag": (lambda: r.call("setBoolean", [r.vr["error_flag"]], [True]), ()),
        "getFMUstate": (lambda: r.call("getFMUstate"), STATES),
        "reset": (lambda: r.call("reset"), STATES),
    }
    if real_input:
        calls["setInput"] = (lambda: r.call("setReal", [r.vr[real_input]], [0.0]),
                             ("instantiated", "initializationMode", "stepComplete"))
    return calls


CALL_NAMES = ["setupExperiment", "enterInitializationMode", "exitInitializationMode", "doStep",
              "terminate", "getOutput", "setParameter", "setOutput", "setErrorFlag",
              "getFMUstate", "reset", "setInput"]


@pytest.mark.parametrize("state", STATES)
@pytest.mark.parametrize("name", list(FMUS))
def test_every_call_in_every_state(raw, name, state):
    """Each call of the table in a fresh instance brought to ``state``: fmi2OK where FMI 2.0
    allows it, else fmi2Error with a log message naming the call and the state or the
    variable; a rejected call leaves the instance in its state (checked by the calls that
    are legal there still working)."""
    probe = raw(name)
    for call in CALL_NAMES:
        if call not in _calls(probe):
            continue
        r = raw(name, state)
        make, allowed = _calls(r)[call]
        status = make()
        expected = OK if state in allowed else ERROR
        assert status == expected, (name, state, call, status, r.messages)
        if expected == ERROR:
            logged = [m for s, m in r.messages if s == ERROR]
            assert logged, (name, state, call)
            assert state in logged[-1] or any(word in logged[-1] for word in (
                "output", "local", "fixed", "cannot be set")), logged[-1]
            # still in its state: a call legal there works
            for other, (again, where) in _calls(r).items():
                if state in where and other not in ("reset", "exitInitializationMode",
                                                     "terminate", "enterInitializationMode"):
                    assert again() == OK, (name, state, call, other, r.messages)


@pytest.mark.parametrize("name", list(FMUS))
def test_unknown_value_reference_is_an_error_not_a_crash(raw, name):
    r = raw(name, "stepComplete")
    output = _first(r, "output") or _first(r, "output", "Boolean")
    get = "getReal" if r.var[output].type == "Real" else "getBoolean"
    before = getattr(r.fmu, get)([r.vr[output]])
    unknown = len(r.md.modelVariables) + 7
    for _ in range(3):
        assert r.call("getReal", [unknown]) == ERROR
        assert r.call("setReal", [unknown], [1.0]) == ERROR
        assert r.call("getBoolean", [unknown]) == ERROR
    assert any(f"unknown value reference {unknown}" in m for _, m in r.messages)
    assert getattr(r.fmu, get)([r.vr[output]]) == before       # and it goes on working
    assert r.call("doStep", 0.0, H) == OK
    # a Real asked for as a Boolean (and the other way round): an error naming it
    assert r.call("getBoolean", [r.vr[output]]) == (ERROR if get == "getReal" else OK)
    assert r.call("getReal", [r.vr["error_flag"]]) == ERROR
    assert "error_flag" in r.messages[-1][1]


@pytest.mark.parametrize("name", [n for n in FMUS if any(
    v.causality == "input" and v.kind == "Real" for v in FMUS[n])])
def test_nan_is_rejected_and_leaves_the_state(raw, name):
    a, twin = raw(name, "stepComplete"), raw(name, "stepComplete")
    real_input = _first(a, "input")
    outputs = [a.vr[n] for n in a.names("output")]
    assert a.call("setReal", [a.vr[real_input]], [math.nan]) == ERROR
    assert "finite" in a.messages[-1][1] and real_input in a.messages[-1][1]
    assert a.fmu.getReal([a.vr[real_input]]) == twin.fmu.getReal([twin.vr[real_input]])
    assert a.call("setReal", [a.vr[real_input]], [math.inf]) == ERROR
    assert a.call("doStep", 0.0, math.nan) == ERROR
    assert a.call("doStep", math.nan, H) == ERROR
    assert a.call("doStep", 0.0, -H) == ERROR
    assert "state is unchanged" in a.messages[-1][1]
    for r in (a, twin):                    # both step on from the same, unpoisoned state
        assert r.call("doStep", 0.0, H) == OK
    assert a.fmu.getReal(outputs) == twin.fmu.getReal(outputs)
    assert all(math.isfinite(x) for x in a.fmu.getReal(outputs))


@pytest.mark.parametrize("name", list(FMUS))
def test_error_state_allows_inspection_and_reset(raw, name):
    r = raw(name, "error")
    assert r.fmu.getBoolean([r.vr["error_flag"]]) == [True]
    assert r.call("doStep", 0.0, H) == ERROR
    assert r.call("reset") == OK                        # back to instantiated, defaults
    r.to("stepComplete")
    assert r.fmu.getBoolean([r.vr["error_flag"]]) == [False]
    assert r.call("doStep", 0.0, H) == OK


@pytest.mark.filterwarnings("ignore::RuntimeWarning")   # numpy on the overflowing ones
@pytest.mark.parametrize("name", list(FMUS))
def test_declared_bounds_are_the_enforced_ones(raw, name):
    """min/max in modelDescription are inclusive: the declared bound passes the range
    check and the next double outside it is rejected at fmi2ExitInitializationMode,
    naming the parameter. Parameters whose range also depends on others are left out."""
    # ranges that depend on other parameters: eps33T > d31^2 Y_p, l >= r + |e|, lo < hi
    cross = {"permittivity_t", "rod_length", "band_lo", "band_hi"}
    checked = 0
    for var in FMUS[name]:
        if var.causality != "parameter" or var.kind != "Real" or var.name in cross:
            continue
        for bound, outside in ((var.min, -math.inf), (var.max, math.inf)):
            if bound is None:
                continue
            extra = {"parameters_from": "geometry"} if var.name in GEOMETRY.get(name, ()) \
                else USED_WITH.get(name, {}).get(var.name, {})
            for value, status in ((bound, OK), (math.nextafter(bound, outside), ERROR)):
                r = raw(name)
                assert r.call("setupExperiment", startTime=0.0) == OK
                for key, v in extra.items():
                    setter = "setString" if isinstance(v, str) else "setReal"
                    assert r.call(setter, [r.vr[key]], [v]) == OK
                assert r.call("setReal", [r.vr[var.name]], [value]) == OK
                assert r.call("enterInitializationMode") == OK
                got = r.call("exitInitializationMode")
                if status == OK and got == ERROR:
                    # in range, but a model the arithmetic cannot hold (mass = 5e-324
                    # overflows, density = 5e-324 gives a beam mass of 0): fmi2Error
                    # with a message, but not the parameter's range check
                    assert f"{var.name} must" not in r.messages[-1][1], r.messages
                else:
                    assert got == status, (var.name, value, r.messages)
                if status == ERROR:
                    assert var.name in r.messages[-1][1]
                checked += 1
    assert checked > 0


#: the settings under which a parameter is used (it is not checked otherwise)
_CHIRP, _RANDOM = {"kind": "chirp"}, {"kind": "random", "band_hi": 20.0, "psd": 1.0}
USED_WITH = {"BaseExcitation": {
    "start_hz": _CHIRP, "stop_hz": _CHIRP, "duration": _CHIRP,
    "acceleration": {"kind": "chirp", "constant": "acceleration"},
    "psd": {"kind": "random", "band_hi": 20.0}, "seed": _RANDOM}}

GEOMETRY = {"DrivingBeam": ("length", "width", "thickness", "density", "youngs_modulus"),
            "PiezoBimorph": ("length", "width", "piezo_thickness", "substrate_thickness",
                             "piezo_density", "substrate_density", "piezo_youngs_modulus",
                             "substrate_youngs_modulus")}

RESTORE = textwrap.dedent("""
    import json, sys
    import piezofmu
    from piezofmu.cosim.instance import FmuInstance
    fmu, mode, data_file = sys.argv[1:4]
    params = json.loads(sys.argv[4])
    steps = [(0.0, {}), (1, {"f_contact": 0.02}), (2, {"impulse": 1e-5})]
    def run(inst, n):
        rows = []
        for i in range(n):
            if i == 3 and "f_contact" in inst.variables:
                inst.set(f_contact=0.03, impulse=2e-5)
            if i == 3 and "z_lower" in inst.variables:
                inst.set(z_lower=1.3e-3, zdot_lower=0.2)
            inst.step(7e-4)
            rows.append(inst.get(*[n for n, v in inst.variables.items()
                                   if v.causality == "output" and v.type == "Real"]))
        return rows
    if mode == "save":
        inst = FmuInstance(fmu, parameters=params)
        run(inst, 10)
        state = inst.get_state()
        open(data_file, "wb").write(inst.serialize(state))
        print(json.dumps({"time": inst.time, "rows": run(inst, 10)}))
    else:
        inst = FmuInstance(fmu)            # default parameters
        inst.set_state(inst.deserialize(open(data_file, "rb").read(), float(mode)))
        print(json.dumps({"rows": run(inst, 10)}))
""")

RESTORE_PARAMS = {
    "DrivingBeam": {"mass": 2.0e-3, "stiffness": 17.0, "base_amplitude": 1e-3,
                    "base_frequency": 12.0, "model": "euler_bernoulli"},
    "PiezoBimorph": {"mass": 4.0e-3, "resistance": 3.3e4, "base_amplitude": 1e-3,
                     "base_frequency": 30.0, "base_excited": True},
    "ImpactController": {"crank_radius": 1.2e-3, "rod_length": 2e-3, "z_base": 1e-3},
    "BaseExcitation": {"kind": "chirp", "amplitude": 1e-3, "start_hz": 5.0,
                       "stop_hz": 40.0, "duration": 0.5},
    "ContactForce": {"stiffness": 3.0e7, "restitution": 0.4, "rest_gap": 1e-3,
                     "z_lower": 1.1e-3},
}


@pytest.mark.parametrize("name", list(FMUS))
def test_state_restored_in_a_fresh_process_reproduces_the_run(fmu_dir, tmp_path, name):
    """Serialize in one process; in another, an instance with default parameters
    deserializes and sets the state: the outputs follow the original run bit for bit."""
    fmu, data = str(fmu_dir / f"{name}.fmu"), str(tmp_path / "state.bin")
    params = json.dumps(RESTORE_PARAMS.get(name, {}))
    env = dict(os.environ, PYTHONPATH=str(ROOT))

    def run(*args):
        done = subprocess.run([sys.executable, "-c", RESTORE, fmu, *args, data, params],
                              capture_output=True, text=True, timeout=120, env=env)
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout.splitlines()[-1])

    saved = run("save")
    restored = run(repr(saved["time"]))
    assert restored["rows"] == saved["rows"]
    assert saved["rows"][0] != saved["rows"][-1] or name == "ImpactController"


def test_a_state_of_another_fmu_or_no_state_is_an_error(raw):
    beam, piezo = raw("DrivingBeam", "stepComplete"), raw("PiezoBimorph", "stepComplete")
    state = beam.fmu.getFMUstate()
    data = beam.fmu.serializeFMUstate(state)
    for target, payload, words in ((piezo, data, "another FMU"),
                                   (beam, b"no state at all" * 9, "no serialized state"),
                                   (beam, data[:-20], None)):
        try:
            restored = target.fmu.deSerializeFMUstate(data if payload is None else payload)
        except FMICallException as error:
            assert error.status == ERROR and words in target.messages[-1][1]
            continue
        # truncated bytes with a valid header: fmi2SetFMUstate refuses them
        assert words is None
        assert target.call("setFMUstate", restored) == ERROR
        assert "no FMU state" in target.messages[-1][1]
    # a damaged state (right FMU, physics part missing): fmi2Error, not fmi2Fatal
    magic, guid, body = bytes(data).split(b"\n", 2)       # the shim's header, then JSON
    damaged = json.loads(body)
    del damaged["slave"]["x"]
    restored = beam.fmu.deSerializeFMUstate(b"\n".join([magic, guid,
                                                        json.dumps(damaged).encode()]))
    before = beam.fmu.getReal([beam.vr["z"]])
    assert beam.call("setFMUstate", restored) == ERROR
    assert "cannot be restored" in beam.messages[-1][1]
    assert beam.fmu.getReal([beam.vr["z"]]) == before
    assert beam.call("doStep", 0.0, H) == OK and piezo.call("doStep", 0.0, H) == OK
    beam.fmu.freeFMUstate(state)
