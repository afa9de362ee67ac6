"""fmi2DoStep, fmi2GetFMUstate, fmi2SetFMUstate and fmi2FreeFMUstate made by the status
shim itself, straight into the slave (fmu_sources/shim/status_shim.c, piezofmu/fmi/shim.py):
the same statuses, log messages (in order, with their categories), fmi2LastSuccessfulTime
and fmi2Terminated as through pythonfmu's library, in every case its path distinguishes (a
step refused in each state, after an error, after terminate, an exception escaping the
slave: fmi2Fatal with pythonfmu's message, then fmi2Fatal for good), on the host's thread or
another; and the same bits. A saved state carries the two status inquiries (both paths).

pythonfmu's path is forced by making the slave's registration fail (``register_direct_calls``
of the bundled package); that the direct path is taken shows in pythonfmu's own
fmi2LastSuccessfulTime, which no direct step reaches (it stays NaN).
"""
import ctypes
import os
import sys
import threading
from pathlib import Path

import pytest
from fmpy import calloc, free, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2FMUstate)
from pythonfmu.enums import Fmi2Status
from pythonfmu.logmsg import LogMsg

from piezofmu.cosim.library import _unzipped
from piezofmu.packaging.build import bundled_package_name, slave_module_name

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="the shim is Linux only")
OK, DISCARD, ERROR, FATAL = 0, 2, 3, 4
DO_STEP_STATUS, LAST_SUCCESSFUL_TIME, TERMINATED = 0, 2, 3      # fmi2StatusKind
BEAM = dict(base_amplitude=1e-3, base_frequency=12.5, zdot_start=0.05)
PARAMETERS = {"DrivingBeam": BEAM, "PiezoBimorph": BEAM, "ImpactController": {"lever_gain": 1.0}}
H = 1e-3


class Host:
    """One instance through raw FMI calls: ``call`` returns (status, the messages logged
    during the call as (status, category, message))."""

    def __init__(self, fmu: Path, name: str, instance: str):
        md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.outputs = [v.valueReference for v in md.modelVariables
                        if v.causality == "output" and v.type == "Real"]
        self.log = []
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=_unzipped(fmu),
                             modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName=instance)
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        self.name = name

    def _log(self, env, instance, status, category, message):
        self.log.append((status, category and category.decode(), message.decode()))

    def call(self, function, *args):
        start = len(self.log)
        status = self.fmu._functions[function](self.fmu.component, *args)
        return status, self.log[start:]

    def step(self, t, h):
        return self.call("fmi2DoStep", t, h, 0)

    def statuses(self):
        """What fmi2GetRealStatus(fmi2LastSuccessfulTime) and fmi2GetBooleanStatus(
        fmi2Terminated) answer, with their statuses (repr: NaN compares)."""
        time, flag = ctypes.c_double(), ctypes.c_int()
        real = self.call("fmi2GetRealStatus", LAST_SUCCESSFUL_TIME, ctypes.byref(time))
        boolean = self.call("fmi2GetBooleanStatus", TERMINATED, ctypes.byref(flag))
        return real, repr(time.value), boolean, flag.value

    def inner_last_successful_time(self) -> float:
        """pythonfmu's own fmi2LastSuccessfulTime (its component is the shim's first field)."""
        inner = ctypes.CDLL(str(Path(self.fmu.unzipDirectory, "binaries", "linux64",
                                     "pythonfmu-export.so")), mode=os.RTLD_NOW | os.RTLD_NOLOAD)
        function = inner.fmi2GetRealStatus
        function.argtypes = (ctypes.c_void_p, ctypes.c_int, ctypes.POINTER(ctypes.c_double))
        time = ctypes.c_double()
        component = ctypes.c_void_p.from_address(self.fmu.component).value
        assert function(component, LAST_SUCCESSFUL_TIME, ctypes.byref(time)) == OK
        return time.value

    def initialize(self, **parameters):
        for name, value in parameters.items():
            reference = (ctypes.c_uint * 1)(self.vr[name])
            assert self.call("fmi2SetReal", reference, 1, (ctypes.c_double * 1)(value))[0] == OK
        assert self.call("fmi2SetupExperiment", 0, 0.0, 0.0, 0, 0.0)[0] == OK
        assert self.call("fmi2EnterInitializationMode")[0] == OK
        return self.call("fmi2ExitInitializationMode")

    def outputs_now(self):
        values = (ctypes.c_double * len(self.outputs))()
        assert self.call("fmi2GetReal", (ctypes.c_uint * len(self.outputs))(*self.outputs),
                         len(self.outputs), values)[0] == OK
        return list(values)

    def get_state(self):
        state = fmi2FMUstate()
        return state, self.call("fmi2GetFMUstate", ctypes.byref(state))

    def free(self):
        self.fmu.fmi2FreeInstance(self.fmu.component)


@pytest.fixture
def hosts(fmu_dir, monkeypatch):
    """hosts(name, direct) -> a Host whose slave registered for the direct calls or, with
    direct False, did not (pythonfmu's path); freed after the test."""
    made = []

    def make(name, direct=True):
        fmu = fmu_dir / f"{name}.fmu"
        if direct:
            made.append(Host(fmu, name, f"{name}_host"))
            return made[-1]
        if not made:       # the bundled package is imported by the first instance
            made.append(Host(fmu, name, f"{name}_first"))
        support = sys.modules[f"{bundled_package_name()}.fmi.slave_support"]
        with monkeypatch.context() as patch:
            patch.setattr(support, "register_direct_calls", lambda slave: False)
            made.append(Host(fmu, name, f"{name}_host"))
        return made[-1]

    yield make
    for host in made:
        host.free()


def both(hosts, name, script):
    """``script(host)`` on a host of each path: their transcripts, the direct path's first."""
    return [script(hosts(name, direct)) for direct in (True, False)]


def calling_sequence(host):
    """Steps refused before initialization, with NaN, negative and infinite lengths, after
    terminate, accepted ones, states, and the status inquiries after each."""
    transcript = [host.statuses(), host.step(0.0, H), host.statuses()]
    transcript.append(host.initialize(**PARAMETERS.get(host.name, {})))
    for t, h in ((0.0, H), (H, float("nan")), (H, -H), (H, float("inf")), (H, 2 * H),
                 (float("nan"), H)):
        transcript += [host.step(t, h), host.statuses()]
    state, got = host.get_state()
    transcript += [got, host.step(3 * H, H), host.call("fmi2SetFMUstate", state),
                   host.outputs_now(), host.call("fmi2FreeFMUstate", ctypes.byref(state))]
    flag = ctypes.c_int()
    transcript += [host.call("fmi2GetStatus", DO_STEP_STATUS, ctypes.byref(flag)),
                   host.call("fmi2GetRealStatus", DO_STEP_STATUS,
                             ctypes.byref(ctypes.c_double())),
                   host.call("fmi2GetBooleanStatus", DO_STEP_STATUS, ctypes.byref(flag))]
    transcript += [host.call("fmi2Terminate"), host.step(3 * H, H), host.statuses()]
    # a reset slave is a new one (it registers anew); the two statuses start again
    transcript += [host.call("fmi2Reset"), host.statuses(),
                   host.initialize(**PARAMETERS.get(host.name, {})), host.step(0.0, H),
                   host.statuses()]
    return transcript


@pytest.mark.parametrize("name", ["DrivingBeam", "PiezoBimorph", "ImpactController",
                                  "ContactForce", "BaseExcitation"])
def test_the_calling_sequence_gives_what_pythonfmus_path_gives(hosts, name):
    direct, fallback = both(hosts, name, calling_sequence)
    assert direct == fallback
    # what that is: a refused step is fmi2Error with the slave's message and changes nothing,
    # the two statuses included (pythonfmu's rule made the FMU "terminated" for good)
    assert direct[0] == ((OK, []), "nan", (OK, []), 0)
    status, messages = direct[1]
    assert status == ERROR and messages == [
        (ERROR, "logStatusError", f"{name}_host: fmi2DoStep is not allowed in state "
                                  "instantiated (FMI 2.0 allows it in stepComplete)")]
    assert direct[2] == ((OK, []), "nan", (OK, []), 0)
    assert direct[4] == (OK, []) and direct[5][1] == repr(H)
    assert direct[6][0] == ERROR and "must be finite" in direct[6][1][0][2]
    assert direct[7] == ((OK, []), repr(H), (OK, []), 0)     # refused: as it was
    assert direct[13] == ((OK, []), repr(3 * H), (OK, []), 0)
    assert direct[15] == ((OK, []), repr(3 * H), (OK, []), 0)   # refused from t = NaN
    assert direct[-7][0] == ERROR and "state terminated" in direct[-7][1][0][2]
    # FMI 2.0: after fmi2Reset the FMU is as after fmi2Instantiate (pythonfmu kept both)
    assert direct[-4] == ((OK, []), "nan", (OK, []), 0)
    assert direct[-2] == (OK, []) and direct[-1][1] == repr(H)


def test_the_direct_path_is_taken_and_pythonfmus_otherwise(hosts):
    direct, fallback = hosts("DrivingBeam"), hosts("DrivingBeam", direct=False)
    for host in (direct, fallback):
        host.initialize(**BEAM)
        for k in range(3):
            assert host.step(k * H, H) == (OK, [])
    assert direct.statuses()[1] == fallback.statuses()[1] == repr(3 * H)
    assert repr(direct.inner_last_successful_time()) == "nan"     # pythonfmu never stepped
    assert fallback.inner_last_successful_time() == 3 * H
    # a reset builds a new slave, which registers (the forcing is gone by now)
    for host in (direct, fallback):
        assert host.call("fmi2Reset") == (OK, [])
        host.initialize(**BEAM)
        assert host.step(0.0, 2 * H) == (OK, [])
        assert host.statuses()[1] == repr(2 * H)
    assert repr(direct.inner_last_successful_time()) == "nan"
    assert fallback.inner_last_successful_time() == 3 * H


def test_a_step_after_an_error_and_the_error_itself(hosts):
    def script(host):
        status, messages = host.initialize(mass=-1.0)
        return [(status, messages), host.step(0.0, H), host.statuses(), host.get_state()[1]]
    direct, fallback = both(hosts, "DrivingBeam", script)
    assert direct == fallback
    assert direct[0][0] == ERROR and "invalid parameter" in direct[0][1][-1][2]
    assert direct[1][0] == ERROR and "state error" in direct[1][1][0][2]


def exploding(method, *, before=True):
    """A replacement of a slave method that queues two messages (one without a category)
    and raises."""
    def explode(slave, *args):
        if before:
            slave.log("about to fail", Fmi2Status.warning)
            slave.log_queue.append(LogMsg(Fmi2Status.ok, None, "no category"))
        raise RuntimeError(f"{method} failed on purpose")
    return explode


@pytest.mark.parametrize("queued", [False, True])
@pytest.mark.parametrize("method, what", [("do_step", "doStep"),
                                          ("_get_fmu_state", "_get_fmu_state"),
                                          ("_set_fmu_state", "_set_fmu_state")])
def test_an_exception_escaping_the_slave_is_fatal_with_pythonfmus_message(
        hosts, monkeypatch, method, what, queued):
    def script(host):
        host.initialize(**BEAM)
        assert host.step(0.0, H) == (OK, [])
        state, _ = host.get_state()
        slave_class = sys.modules[slave_module_name("PiezoBimorph")].PiezoBimorph
        with monkeypatch.context() as patch:
            patch.setattr(slave_class, method, exploding(method, before=queued))
            failed = {"do_step": lambda: host.step(H, H),
                      "_get_fmu_state": lambda: host.get_state()[1],
                      "_set_fmu_state": lambda: host.call("fmi2SetFMUstate", state)}[method]()
        # fmi2Fatal is final, whatever is called next (the slave would work again)
        return [failed, host.step(H, H), host.statuses(), host.get_state()[1],
                host.call("fmi2FreeFMUstate", ctypes.byref(state))]
    direct, fallback = both(hosts, "PiezoBimorph", script)
    fatal = f"Fatal py exception encountered: [{what}] PyObject_CallMethod\n"
    queue = [(Fmi2Status.warning, "logStatusWarning", "about to fail"),
             (Fmi2Status.ok, None, "no category")] if queued else []
    assert direct[0] == (FATAL, [*queue, (FATAL, None, f"{fatal}RuntimeError('{method} "
                                                       "failed on purpose')")])
    assert direct[1:] == fallback[1:] == [(FATAL, []), ((FATAL, []), "0.0", (FATAL, []), 0),
                                          (FATAL, []), (FATAL, [])]
    # pythonfmu delivers the queued messages with the exception still set: a Python host's
    # logger (ctypes) then swallows it, and its message is lost; the shim fetches it first
    assert fallback[0] == ((FATAL, [*queue, (FATAL, None, fatal + "unknown error")])
                           if queued else direct[0])


def saved_statuses(host, other, monkeypatch):
    """States saved at steps that leave different status inquiries (fmi2OK; fmi2Discard,
    which makes the FMU terminated), set back, serialized and deserialized, updated, and
    one refused (``other``'s, another FMU): the status inquiries after each call."""
    host.initialize(**BEAM)
    host.step(0.0, H)
    first, _ = host.get_state()                  # at H, not terminated
    transcript = [host.step(H, H), host.statuses()]
    slave_class = sys.modules[slave_module_name("DrivingBeam")].DrivingBeam
    with monkeypatch.context() as patch:         # a step the slave discards without an error
        patch.setattr(slave_class, "do_step", lambda slave, t, h: False)
        # of a length the shim has not armed (an armed length's step is the shim's)
        transcript += [host.step(2 * H, 0.5 * H), host.statuses()]
    ended, _ = host.get_state()                  # terminated, last successful time 2 H
    transcript += [host.call("fmi2SetFMUstate", first), host.statuses(),
                   host.step(H, 3 * H), host.statuses(),
                   host.call("fmi2SetFMUstate", ended), host.statuses()]
    restored = host.fmu.deSerializeFMUstate(host.fmu.serializeFMUstate(ended))
    transcript += [host.call("fmi2SetFMUstate", first), host.statuses(),
                   host.call("fmi2SetFMUstate", restored), host.statuses()]
    # an earlier state updated by fmi2GetFMUstate holds the statuses of now
    transcript += [host.call("fmi2GetFMUstate", ctypes.byref(first)), host.step(2 * H, H),
                   host.call("fmi2SetFMUstate", first), host.statuses()]
    other.initialize(**BEAM)
    foreign, _ = other.get_state()
    host.step(2 * H, H)
    transcript += [host.call("fmi2SetFMUstate", foreign)[0], host.statuses()]
    for state in (first, ended, restored):
        host.call("fmi2FreeFMUstate", ctypes.byref(state))
    other.call("fmi2FreeFMUstate", ctypes.byref(foreign))
    return transcript


def test_a_saved_state_carries_the_status_inquiries(hosts, monkeypatch):
    """FMI 2.0 (2.1.8): the FMU state includes the FMU's "internal status information", and
    fmi2SetFMUstate makes the saved state the actual one: after it fmi2LastSuccessfulTime
    and fmi2Terminated are what they were at fmi2GetFMUstate, also after serialization; a
    state refused leaves them. Both paths alike."""
    direct, fallback = both(hosts, "DrivingBeam", lambda host: saved_statuses(
        host, hosts("PiezoBimorph"), monkeypatch))
    assert direct == fallback

    def now(time, terminated):
        return (OK, []), repr(time), (OK, []), terminated
    assert direct[:4] == [(OK, []), now(2 * H, 0), (DISCARD, []), now(2 * H, 1)]
    assert direct[4:10] == [(OK, []), now(H, 0), (OK, []), now(4 * H, 0),
                            (OK, []), now(2 * H, 1)]                # set: as when saved
    assert direct[10:14] == [(OK, []), now(H, 0), (OK, []), now(2 * H, 1)]  # deserialized
    assert direct[14:18] == [(OK, []), (OK, []), (OK, []), now(2 * H, 1)]    # updated
    assert direct[18:] == [ERROR, now(3 * H, 1)]                    # refused: unchanged


def test_a_state_of_the_older_format_is_refused_at_deserialization(hosts):
    """Bytes of format 1 (no status inquiries in the header) are refused, with why."""
    host = hosts("DrivingBeam")
    host.initialize(**BEAM)
    state, _ = host.get_state()
    head, guid, body = host.fmu.serializeFMUstate(state).split(b"\n", 2)
    assert head.startswith(b"piezofmu FMU state 2 ")
    older = b"\n".join([b"piezofmu FMU state 1", guid, body])
    handle = fmi2FMUstate()
    status, messages = host.call("fmi2DeSerializeFMUstate", older, len(older),
                                 ctypes.byref(handle))
    assert status == ERROR and "another format" in messages[-1][2] and not handle
    host.call("fmi2FreeFMUstate", ctypes.byref(state))


def run(host):
    """Steps of repeated and new lengths, impulses, a failed event trial rolled back:
    every output after each call."""
    host.initialize(**BEAM)
    impulse = (ctypes.c_uint * 1)(host.vr["impulse"])
    outputs, t = [], 0.0
    for k, h in enumerate((H, H, 0.37 * H, H, 2 * H, H)):
        if k % 2:
            host.call("fmi2SetReal", impulse, 1, (ctypes.c_double * 1)(1e-5))
        state, _ = host.get_state()
        assert host.step(t, 0.5 * h)[0] == OK
        outputs.append(host.outputs_now())
        host.call("fmi2SetFMUstate", state)
        host.call("fmi2FreeFMUstate", ctypes.byref(state))
        assert host.step(t, h)[0] == OK
        t += h
        outputs.append(host.outputs_now())
    return outputs


def test_the_same_bits_on_the_hosts_thread_and_on_another(hosts):
    direct, fallback = both(hosts, "PiezoBimorph", run)
    assert direct == fallback
    done = {}

    def on_a_thread(direct):
        host = hosts("PiezoBimorph", direct)     # made here, stepped on the worker
        worker = threading.Thread(target=lambda: done.setdefault(direct, run(host)))
        worker.start()
        worker.join()
    on_a_thread(True)
    on_a_thread(False)
    assert done[True] == done[False] == direct


def test_without_a_loaded_shim_nothing_is_registered(tmp_path):
    """A slave whose FMU binary is not a loaded shim (pythonfmu's own, another platform, a
    slave made in Python) registers nothing: every call goes through pythonfmu."""
    from piezofmu.fmi.shim import register_direct_calls

    class Slave:                    # no shim at binaries/linux64/Slave.so beside resources
        resources = str(tmp_path / "resources")
        log_queue = []

        def _get_log_queue(self):
            return self.log_queue
    assert register_direct_calls(Slave()) is False
    Slave.resources = None
    assert register_direct_calls(Slave()) is False
