"""An FMU instance addressed by variable names, on fmpy's FMU2Slave.

Errors from the FMU (status worse than warning) are raised as ``FmuError`` carrying the
messages the FMU logged, so callers can report the cause in one line.
"""
import atexit
import itertools
import os
import shutil
import tempfile
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE)
from fmpy import calloc, free

_counter = itertools.count()
_extracted: dict = {}
_PREFIX = "piezofmu-fmu-"       # + pid: the extraction folders of one process


def _unzipped(path: Path) -> str:
    """One extraction per FMU file and process.

    pythonfmu's library must never be unloaded (it holds Python objects; reloading it after
    dlclose crashes), so instances share one extracted copy and its loaded library. The
    folders are removed when the process exits (normally or by an exception); those of a
    process that was killed are removed by the next one that extracts.
    """
    key = (str(path.resolve()), path.stat().st_mtime_ns)
    if key not in _extracted:
        if not _extracted:
            _remove_stale_extractions()
            atexit.register(_remove_extractions)
        folder = tempfile.mkdtemp(prefix=f"{_PREFIX}{os.getpid()}-")
        try:
            _extracted[key] = extract(str(path), unzipdir=folder)
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise
    return _extracted[key]


def _remove_extractions():
    for folder in _extracted.values():
        shutil.rmtree(folder, ignore_errors=True)


def _remove_stale_extractions():
    """Remove the extraction folders of processes that no longer run."""
    for folder in Path(tempfile.gettempdir()).glob(f"{_PREFIX}*-*"):
        try:
            pid = int(folder.name[len(_PREFIX):].split("-")[0])
            os.kill(pid, 0)
        except ValueError:
            continue
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
        except PermissionError:
            continue            # alive, another user's


class FmuError(RuntimeError):
    """An FMU call failed; ``messages`` holds what the FMU logged."""

    def __init__(self, instance: str, call: str, messages: list[str]):
        self.instance, self.call, self.messages = instance, call, list(messages)
        detail = "; ".join(messages) if messages else "no message logged"
        super().__init__(f"FMU {instance!r}: {call} failed: {detail}")


class FmuInstance:
    """One instantiated co-simulation FMU.

    ``parameters`` maps variable names to start values (set before initialization).
    """

    def __init__(self, path, instance_name: str | None = None, parameters: dict | None = None,
                 start_time: float = 0.0):
        self.path = Path(path)
        self.description = read_model_description(str(self.path))
        self.name = instance_name or f"{self.description.modelName}_{next(_counter)}"
        self.variables = {v.name: v for v in self.description.modelVariables}
        self.messages: list[str] = []
        # Our own logger collects the FMU's messages; keep references: C calls them.
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(guid=self.description.guid, unzipDirectory=_unzipped(self.path),
                             modelIdentifier=self.description.coSimulation.modelIdentifier,
                             instanceName=self.name)
        self._call("instantiate", lambda: self.fmu.instantiate(callbacks=self._callbacks,
                                                               loggingOn=True))
        self.time = float(start_time)
        try:
            self.set(**(parameters or {}))
            self._call("setupExperiment", lambda: self.fmu.setupExperiment(startTime=self.time))
            self._call("enterInitializationMode", self.fmu.enterInitializationMode)
            self._call("exitInitializationMode", self.fmu.exitInitializationMode)
        except BaseException:
            self.close()
            raise

    def _log(self, env, instance, status, category, message):
        self.messages.append(message.decode("utf-8", "replace") if message else "")

    def _call(self, what: str, fn):
        start = len(self.messages)
        try:
            return fn()
        except FMICallException as error:
            raise FmuError(self.name, what, self.messages[start:] or [str(error)]) from None

    def vr(self, name: str) -> int:
        try:
            return self.variables[name].valueReference
        except KeyError:
            raise KeyError(f"FMU {self.name!r} has no variable {name!r}") from None

    def set(self, **values):
        """Set variables by name; the FMI type follows the model description."""
        for name, value in values.items():
            kind = self.variables[name].type if name in self.variables else None
            vr = [self.vr(name)]
            if kind == "Boolean":
                self._call(f"setBoolean({name})", lambda: self.fmu.setBoolean(vr, [bool(value)]))
            elif kind == "String":
                self._call(f"setString({name})",
                           lambda: self.fmu.setString(vr, [str(value)]))
            else:
                self._call(f"setReal({name})", lambda: self.fmu.setReal(vr, [float(value)]))

    def get(self, *names):
        """Values by name (a single value for one name); all Reals in one getReal call."""
        reals = [n for n in names if self.variables[n].type == "Real"]
        values = dict(zip(reals, self.fmu.getReal([self.vr(n) for n in reals]))) if reals else {}
        for name in names:
            kind = self.variables[name].type
            if kind == "Boolean":
                values[name] = bool(self.fmu.getBoolean([self.vr(name)])[0])
            elif kind == "String":
                value = self.fmu.getString([self.vr(name)])[0]
                values[name] = value.decode() if isinstance(value, bytes) else value
        return values[names[0]] if len(names) == 1 else [values[n] for n in names]

    def set_derivative(self, name: str, value: float):
        """First time derivative of the Real input ``name`` over the next doStep
        (fmi2SetRealInputDerivatives, order 1)."""
        self._call(f"setRealInputDerivatives({name})",
                   lambda: self.fmu.setRealInputDerivatives([self.vr(name)], [1], [float(value)]))

    def get_derivative(self, name: str) -> float:
        """First time derivative of the Real output ``name`` now (fmi2GetRealOutputDerivatives)."""
        return self._call(f"getRealOutputDerivatives({name})",
                          lambda: self.fmu.getRealOutputDerivatives([self.vr(name)], [1]))[0]

    def step(self, h: float):
        """doStep from the current time by h (s), allowing later rollback."""
        self._call("doStep", lambda: self.fmu.doStep(self.time, h,
                                                     noSetFMUStatePriorToCurrentPoint=False))
        self.time += h

    def get_state(self):
        """(FMU state handle, time); free it with ``free_state``."""
        return self._call("getFMUstate", self.fmu.getFMUstate), self.time

    def set_state(self, state):
        handle, self.time = state
        self._call("setFMUstate", lambda: self.fmu.setFMUstate(handle))

    def free_state(self, state):
        self._call("freeFMUstate", lambda: self.fmu.freeFMUstate(state[0]))

    def serialize(self, state) -> bytes:
        return bytes(self._call("serializeFMUstate", lambda: self.fmu.serializeFMUstate(state[0])))

    def deserialize(self, data: bytes, time: float):
        return self._call("deSerializeFMUstate", lambda: self.fmu.deSerializeFMUstate(data)), time

    def close(self):
        try:
            self.fmu.terminate()
        except FMICallException:
            pass
        # fmi2FreeInstance only: FMU2Slave.freeInstance would also unload the library.
        self.fmu.fmi2FreeInstance(self.fmu.component)
