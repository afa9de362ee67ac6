"""An FMU instance addressed by variable names, on fmpy's FMU2Slave.

Errors from the FMU (status worse than warning) are raised as ``FmuError`` carrying the
messages the FMU logged, so callers can report the cause in one line.

Cost: a master calls doStep and reads outputs thousands of times per simulated second, so
the hot calls (doStep, the output reads, getFMUstate/setFMUstate/freeFMUstate) go straight
to the ctypes functions fmpy loaded, with preallocated argument arrays, instead of through
fmpy's per-call wrappers; and all Real (and Boolean) outputs are read in one call per
communication point and kept until the FMU is stepped, set or restored (the outputs read
so far: the batch grows with the first read of another output). Callers on the hot path
(the master, the recorder, the guards) take their outputs' positions once (``slots``) and
index the one list ``read()`` returns. An FMU file is extracted, its model description
parsed and its library loaded once per process (``library``).
"""
import ctypes
import itertools
from pathlib import Path

from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (fmi2Boolean, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                       fmi2CallbackAllocateMemoryTYPE, fmi2FMUstate, fmi2Integer, fmi2Real,
                       fmi2ValueReference)
from fmpy import calloc, free

from .library import _description, _slave, _unzipped
from .library import loaded_fmus, remove_extractions  # noqa: F401  (sweeps use them here)

_counter = itertools.count()
_WARNING = 1          # fmi2Warning: worse statuses are errors
#: FMI type -> (conversion of a value, fmpy setter) of ``FmuInstance.set``
_SETTERS = {"Real": (float, "setReal"), "Boolean": (bool, "setBoolean"),
            "String": (str, "setString")}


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
        # shared by the instances of one file: read only
        self.description, self.variables, self.inert_inputs = _description(self.path)
        self.name = instance_name or f"{self.description.modelName}_{next(_counter)}"
        self.messages: list[str] = []
        # Our own logger collects the FMU's messages; keep references: C calls them.
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = _slave(self.description, _unzipped(self.path), self.name)
        self._call("instantiate", lambda: self.fmu.instantiate(callbacks=self._callbacks,
                                                               loggingOn=True))
        self._bind_fast_calls()
        self.time = float(start_time)
        try:
            self.set(**(parameters or {}))
            self._call("setupExperiment", lambda: self.fmu.setupExperiment(startTime=self.time))
            self._call("enterInitializationMode", self.fmu.enterInitializationMode)
            self._call("exitInitializationMode", self.fmu.exitInitializationMode)
        except BaseException:
            self.close()
            raise

    def _bind_fast_calls(self):
        """The ctypes functions and argument arrays of the hot calls (see the module doc)."""
        functions, self._component = self.fmu._functions, self.fmu.component
        self._do_step = functions["fmi2DoStep"]
        self._get_real = functions["fmi2GetReal"]
        self._get_boolean = functions["fmi2GetBoolean"]
        self._get_state = functions["fmi2GetFMUstate"]
        self._set_state = functions["fmi2SetFMUstate"]
        self._free_state = functions["fmi2FreeFMUstate"]
        self._set_real = functions["fmi2SetReal"]
        self._real_inputs = {}    # value references -> (vr array, value array) of setReal
        self._set_input_derivatives = functions["fmi2SetRealInputDerivatives"]
        self._input_slopes = {}   # input name -> (vr, order, value arrays) of its slope
        self._get_derivatives = functions["fmi2GetRealOutputDerivatives"]
        self._values = None       # the batched outputs now (list in slot order), None: unknown
        self._partial = None      # the same list with only the few outputs (``few``) read
        self._few = None          # (vr array, value array, their slots) of ``read_few``
        self._derived = None      # (name, order, [derivatives 1..order]) now, None: unknown
        self._derivative_arrays = {}  # (name, order) -> (vr array, order array, value array)
        self._slot = {}           # output name -> its position in ``read()``'s list
        self._batch = {"Real": [], "Boolean": []}
        self._arrays = {}         # kind -> (vr array, value array)

    def _watch(self, names):
        """Add outputs to the batch read by ``read()`` (slots are kept: appended only)."""
        for name in names:
            var = self.variables.get(name)
            if var is None or var.causality != "output" or var.type not in self._batch \
                    or name in self._slot:
                continue
            self._slot[name] = len(self._slot)
            batch = self._batch[var.type]
            batch.append(name)
            ctype = fmi2Real if var.type == "Real" else fmi2Boolean
            self._arrays[var.type] = ((fmi2ValueReference * len(batch))(
                *(self.vr(n) for n in batch)), (ctype * len(batch))())
        self._values = self._partial = self._derived = None

    def slots(self, *names) -> tuple:
        """Positions of the outputs ``names`` in the list ``read()`` returns (they join
        the batch; a position never changes)."""
        self._watch(names)
        try:
            return tuple(self._slot[name] for name in names)
        except KeyError as missing:
            raise KeyError(f"FMU {self.name!r} has no Real or Boolean output {missing}") \
                from None

    def few(self, *names) -> tuple:
        """Make the Real outputs ``names`` the ones ``read_few`` reads (they join the batch
        too); their positions (``slots``)."""
        slots = self.slots(*names)
        if any(self.variables[name].type != "Real" for name in names):
            raise KeyError(f"FMU {self.name!r}: read_few reads Real outputs, not {names}")
        self._few = ((fmi2ValueReference * len(names))(*(self.vr(n) for n in names)),
                     (fmi2Real * len(names))(), slots)
        self._partial = None
        return slots

    def read_few(self) -> list:
        """``read()``'s list where it is known; else one getReal of the few outputs alone
        (``few``; a state inside an event search needs no more), in a list of the same
        layout whose other positions are None, kept until the next step, set or restore."""
        if self._values is not None or self._few is None:
            return self.read()
        partial = self._partial
        if partial is None:
            vrs, buffer, slots = self._few
            start = len(self.messages)
            self._check("get outputs", self._get_real(self._component, vrs, len(vrs), buffer),
                        start)
            partial = [None] * len(self._slot)
            for slot, value in zip(slots, buffer):
                partial[slot] = value
            self._partial = partial
        return partial

    def _check(self, what: str, status: int, start: int):
        """Raise FmuError for a status worse than warning, in the context of fmpy's
        FMICallException (as the calls through fmpy's wrappers do)."""
        if status > _WARNING:
            try:
                raise FMICallException(function=what, status=status)
            except FMICallException as error:
                raise FmuError(self.name, what, self.messages[start:] or [str(error)]) \
                    from None

    def read(self) -> list:
        """The batched outputs now, in slot order (``slots``): one getReal (and one
        getBoolean, if any is batched) per communication point, kept until the next step,
        set or state restore. The list is the instance's: read it, do not change it."""
        values = self._values
        if values is None:
            arrays, start = self._arrays, len(self.messages)
            if len(arrays) == 1 and "Real" in arrays:     # Reals alone: the common case
                vrs, buffer = arrays["Real"]
                status = self._get_real(self._component, vrs, len(vrs), buffer)
                if status > _WARNING:
                    self._check("get outputs", status, start)
                self._values = values = buffer[:]
                return values
            reals = arrays.get("Real")
            if reals is not None:
                vrs, buffer = reals
                self._check("get outputs", self._get_real(self._component, vrs, len(vrs),
                                                          buffer), start)
                values = buffer[:]
            if "Boolean" in arrays:
                values = self._with_booleans(values, start)
            self._values = values = values if values is not None else []
        return values

    def _with_booleans(self, reals, start) -> list:
        """Reals and Booleans merged in slot order (the rare FMU with Boolean outputs)."""
        vrs, buffer = self._arrays["Boolean"]
        self._check("get outputs", self._get_boolean(self._component, vrs, len(vrs), buffer),
                    start)
        merged = [None] * len(self._slot)
        for kind, values in (("Real", reals or ()), ("Boolean", [bool(v) for v in buffer])):
            for name, value in zip(self._batch[kind], values):
                merged[self._slot[name]] = value
        return merged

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
        """Set variables by name, one call per FMI type (the type follows the model
        description; Real where it is another). Reals go straight to fmi2SetReal (an
        impulse or a contact force is set during a run), the others through fmpy (they are
        parameters, set once).

        The outputs read are kept where the model structure says that none depends on the
        variables set (an impulse or a held force: the next doStep applies them), else
        read again (feedthrough); output derivatives are always read again (they may
        depend on the inputs held over the next step)."""
        self._derived = None
        if not self.inert_inputs.issuperset(values):
            self._values = self._partial = None
        if len(values) == 1:        # the run's case (an impulse, a held force): one Real
            (name, value), = values.items()
            var = self.variables.get(name)
            if var is not None and var.type == "Real":
                return self._set_reals((name,), (var.valueReference,), (float(value),))
        groups = {}
        for name, value in values.items():
            kind = self.variables[name].type if name in self.variables else None
            groups.setdefault(kind if kind in _SETTERS else "Real", []).append(name)
        for kind, names in groups.items():
            convert, setter = _SETTERS[kind]
            vrs, converted = [self.vr(n) for n in names], [convert(values[n]) for n in names]
            if kind == "Real":
                self._set_reals(names, vrs, converted)
                continue
            self._call(f"set{kind}({', '.join(names)})",
                       lambda: getattr(self.fmu, setter)(vrs, converted))

    def _set_reals(self, names, vrs, values):
        key = tuple(vrs)
        arrays = self._real_inputs.get(key)
        if arrays is None:
            arrays = self._real_inputs[key] = ((fmi2ValueReference * len(vrs))(*vrs),
                                               (fmi2Real * len(vrs))())
        vr_array, value_array = arrays
        value_array[:] = values
        start = len(self.messages)
        status = self._set_real(self._component, vr_array, len(vrs), value_array)
        if status > _WARNING:
            self._check(f"setReal({', '.join(names)})", status, start)

    def get(self, *names):
        """Values by name (a single value for one name); outputs from ``read()``, the
        other Reals in one getReal call."""
        values, slot = self.read(), self._slot
        try:
            return values[slot[names[0]]] if len(names) == 1 else \
                [values[slot[n]] for n in names]
        except KeyError:
            if any(n not in slot for n in names if n in self.variables
                   and self.variables[n].causality == "output"
                   and self.variables[n].type in self._batch):
                self._watch(names)
                return self.get(*names)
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
        self._values = self._partial = self._derived = None
        arrays = self._input_slopes.get(name)
        if arrays is None:      # straight through ctypes: a held slope is set every step
            arrays = self._input_slopes[name] = ((fmi2ValueReference * 1)(self.vr(name)),
                                                 (fmi2Integer * 1)(1), (fmi2Real * 1)())
        vr_array, order_array, value_array = arrays
        value_array[0] = float(value)
        start = len(self.messages)
        status = self._set_input_derivatives(self._component, vr_array, 1, order_array,
                                             value_array)
        if status > _WARNING:
            self._check(f"setRealInputDerivatives({name})", status, start)

    def get_derivative(self, name: str) -> float:
        """First time derivative of the Real output ``name`` now (fmi2GetRealOutputDerivatives;
        kept until the next step, set or restore, like ``output_derivatives``)."""
        return self.output_derivatives(name, 1)[0]

    @property
    def max_output_derivative_order(self) -> int:
        """maxOutputDerivativeOrder of the model description (0: none)."""
        return int(self.description.coSimulation.maxOutputDerivativeOrder or 0)

    def output_derivatives(self, name: str, order: int) -> list:
        """[d/dt, ..., d^order/dt^order] of the Real output ``name`` now, in one
        fmi2GetRealOutputDerivatives call, kept until the next step, set or restore."""
        derived = self._derived
        if derived is not None and derived[0] == name and derived[1] == order:
            return derived[2]
        arrays = self._derivative_arrays.get((name, order))
        if arrays is None:
            arrays = self._derivative_arrays[(name, order)] = (
                (fmi2ValueReference * order)(*([self.vr(name)] * order)),
                (fmi2Integer * order)(*range(1, order + 1)), (fmi2Real * order)())
        vrs, orders, buffer = arrays
        start = len(self.messages)
        self._check(f"getRealOutputDerivatives({name})", self._get_derivatives(
            self._component, vrs, order, orders, buffer), start)
        values = buffer[:]
        self._derived = (name, order, values)
        return values

    def step(self, h: float):
        """doStep from the current time by h (s), allowing later rollback."""
        self._values = self._partial = self._derived = None
        start = len(self.messages)
        status = self._do_step(self._component, self.time, h, 0)
        if status > _WARNING:
            self._check("doStep", status, start)
        self.time += h

    def get_state(self):
        """(FMU state handle, time); free it with ``free_state``."""
        handle, start = fmi2FMUstate(), len(self.messages)
        self._check("getFMUstate", self._get_state(self._component, ctypes.byref(handle)),
                    start)
        return handle, self.time

    def set_state(self, state):
        handle, self.time = state
        self._values = self._partial = self._derived = None
        start = len(self.messages)
        self._check("setFMUstate", self._set_state(self._component, handle), start)

    def free_state(self, state):
        start = len(self.messages)
        self._check("freeFMUstate", self._free_state(self._component, ctypes.byref(state[0])),
                    start)

    def serialize(self, state) -> bytes:
        return bytes(self._call("serializeFMUstate", lambda: self.fmu.serializeFMUstate(state[0])))

    def deserialize(self, data: bytes, time: float):
        self._values = self._partial = self._derived = None
        return self._call("deSerializeFMUstate", lambda: self.fmu.deSerializeFMUstate(data)), time

    def close(self):
        try:
            self.fmu.terminate()
        except FMICallException:
            pass
        # fmi2FreeInstance only: FMU2Slave.freeInstance would also unload the library.
        self.fmu.fmi2FreeInstance(self.fmu.component)
