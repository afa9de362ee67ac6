"""What every piezofmu slave shares: the declared variables, the FMI 2.0 co-simulation
calling sequence, the rules for setting variables, and full, checked state handling.

pythonfmu maps any Python exception to fmi2Fatal (and frees the instance's Python objects,
so the next call crashes). ``FmiSlave`` therefore never raises into the wrapper: a call
that FMI 2.0 forbids, a value reference the FMU lacks, a NaN, or a rejected parameter is
logged with status error and leaves the FMU as it was. The FMU's Linux binary (the shim in
``fmu_sources/shim``) returns fmi2Error for every call during which an error was logged;
without the shim (Windows) the message and ``error_flag`` say it.

States (FMI 2.0, section 4.2.4): instantiated -> initializationMode -> stepComplete ->
terminated; fmi2Reset goes back to instantiated (pythonfmu builds a new slave object). A
failure of the model itself (parameters rejected at fmi2ExitInitializationMode) is state
``error``: the FMU keeps its values for inspection, refuses to step, and sets ``error_flag``
until fmi2Reset or fmi2SetFMUstate with a state saved before the failure.
"""
import math
import operator
import sys

from pythonfmu import Boolean, Fmi2Slave, Real, String
from pythonfmu.enums import Fmi2Causality, Fmi2Status, Fmi2Variability

from .fmu_state import STEPPING, FmuStates
from .published import Slots, published_table
from .shim import register_direct_calls

_TYPES = {"Real": Real, "Boolean": Boolean, "String": String}
_PYTHON = {"Real": (float, int), "Boolean": (bool, int), "String": (str,), "Integer": (int,)}

INSTANTIATED, INITIALIZATION = "instantiated", "initializationMode"
TERMINATED, ERROR = "terminated", "error"
#: causalities a master may set in each state (FMI 2.0, fmi2SetXXX footnotes: parameters
#: are fixed with initial = exact, inputs have a start value)
SETTABLE = {INSTANTIATED: ("parameter", "input"), INITIALIZATION: ("parameter", "input"),
            STEPPING: ("input",), TERMINATED: (), ERROR: ()}
#: states in which fmi2GetXXX may be called
READABLE = (INITIALIZATION, STEPPING, TERMINATED, ERROR)
_INF = math.inf


class Layout:
    """What a list of declared variables (``piezofmu.fmi.variables``) gives the slaves that
    declare it: start values, value references by FMI type, the settable ones per state.
    Made once per list and process (``layout_of``) and shared by their instances.
    Read-only."""

    def __init__(self, variables):
        self.variables = tuple(variables)
        self.start = {var.name: var.start if var.start is not None else _zero(var.kind)
                      for var in self.variables}
        self.declared = dict(enumerate(self.variables))    # value reference -> Var
        #: FMI type -> {value reference: Var}, and -> {value reference: name}
        self.by_kind = {kind: {vr: var for vr, var in self.declared.items()
                               if var.kind == kind} for kind in _PYTHON}
        self.names = {kind: {vr: var.name for vr, var in by_vr.items()}
                      for kind, by_vr in self.by_kind.items()}
        parameters = [var.name for var in self.variables if var.causality == "parameter"]
        #: the parameter values of a values dict, as one tuple (restores compare them; the
        #: first name twice so that one parameter gives a tuple too)
        self.parameter_values = (operator.itemgetter(*parameters, parameters[0]) if parameters
                                 else lambda values: ())
        self._settable = {}        # (FMI type, state) -> settable(...)
        self._slots = {}           # first -> slots(first)

    def settable(self, kind: str, phase: str) -> dict:
        """{value reference: name} of the ``kind`` variables a master may set in ``phase``."""
        table = self._settable.get((kind, phase))
        if table is None:
            table = self._settable[kind, phase] = {vr: var.name for vr, var in
                                                   self.by_kind[kind].items()
                                                   if var.causality in SETTABLE[phase]}
        return table

    def slots(self, first=()) -> Slots:
        """Where the Real outputs go in the shim's table, ``first`` first (``published.py``)."""
        slots = self._slots.get(first)
        if slots is None:
            slots = self._slots[first] = Slots(self.declared, first)
        return slots


_layouts: dict = {}     # id of a variables list -> (the list, its Layout)


def layout_of(variables) -> Layout:
    """The Layout of a variables list, made at its first use in this process."""
    entry = _layouts.get(id(variables))
    if entry is None or entry[0] is not variables:
        entry = _layouts[id(variables)] = (variables, Layout(variables))
    return entry[1]


class SlaveCore:
    """The values of the declared variables (``piezofmu.fmi.variables``) of a slave; the
    rest of what they give is their ``Layout``, shared by the slaves that declare them."""

    _READERS = 64          # batches of value references with a reader (remember_reader)

    def __init__(self, slave, variables):
        layout = layout_of(variables)
        self.slave = slave
        self.layout = layout
        self.values = dict(layout.start)
        self.declared, self.by_kind, self.names = layout.declared, layout.by_kind, layout.names
        self.parameter_values, self.settable = layout.parameter_values, layout.settable
        self.model = None          # the physics object, built at exit_initialization_mode
        self.readers = {}          # (FMI type, *value references) -> reader (remember_reader)

    def register(self):
        """Register the declared variables with pythonfmu, in value reference order, for
        its model description (``FmiSlave.to_xml``, at build time). At run time nothing
        reads pythonfmu's registry: every call is answered from the values and the layout,
        so an instantiation does not make them."""
        for var in self.layout.variables:
            kwargs = dict(causality=getattr(Fmi2Causality, var.causality),
                          variability=getattr(Fmi2Variability, var.effective_variability),
                          description=var.description,
                          getter=self._getter(var.name), setter=self._setter(var.name))
            if var.start is not None:
                kwargs["start"] = var.start
            self.slave.register_variable(_TYPES[var.kind](var.name, **kwargs))

    def remember_reader(self, key, names):
        """Keep a reader of ``names`` (one C-level itemgetter) for the getXXX of ``key``:
        a master reads the same batch of outputs at every communication point."""
        if len(self.readers) >= self._READERS:
            return
        if len(names) > 1:
            self.readers[key] = operator.itemgetter(*names)     # a tuple of the values
        elif names:
            name = names[0]
            self.readers[key] = lambda values: (values[name],)
        else:
            self.readers[key] = lambda values: ()

    def _getter(self, name):
        return lambda: self.values[name]

    def _setter(self, name):
        def set_value(value):
            self.values[name] = value
        return set_value

    def reject(self, message: str):
        """Log an error for the current call (the shim returns fmi2Error for it)."""
        self.slave.log(f"{self.slave.instance_name}: {message}", Fmi2Status.error)

    def fail(self, message: str):
        """The model failed: log it, enter state error and raise the error flag."""
        self.values["error_flag"] = True
        self.slave.phase = ERROR
        self.reject(message)

    def build(self, factory):
        """Call ``factory()`` to build the physics; a ValueError (a parameter out of its
        range) or any other exception (values the model cannot be built from) fails the
        FMU: an exception reaching pythonfmu would be fmi2Fatal."""
        try:
            self.model = factory()
        except ValueError as error:
            self.model = None
            self.fail(f"invalid parameter: {error}")
        except Exception as error:  # noqa: BLE001 - the FMU boundary
            self.model = None
            self.fail(f"the model cannot be built from these parameters: "
                      f"{type(error).__name__}: {error}")


class FmiSlave(FmuStates, Fmi2Slave):
    """Base of the piezofmu slaves. Subclasses set ``VARIABLES`` and implement the hooks
    ``make_model`` (the physics from ``self.core.values``; ValueError rejects the
    parameters), ``advance(current_time, step_size)``, and where needed ``publish``,
    ``inputs_changed`` and the state hooks of ``fmu_state.FmuStates``."""

    VARIABLES = ()
    #: outputs given the first slots of the shim's table, in this order (``published.py``)
    PUBLISHED_FIRST = ()
    #: True: ``advance`` writes its outputs into the shim's table itself (else they are
    #: copied there from the values after it: ``share_outputs``)
    ADVANCE_PUBLISHES = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        _one_path_entry(getattr(self, "resources", None))
        self.core = SlaveCore(self, self.VARIABLES)
        self.phase = INSTANTIATED
        self.start_time = 0.0
        #: the shim's table of published Real outputs (``published.py``)
        self.published = published_table(self,
                                         self.core.layout.slots(self.PUBLISHED_FIRST))
        #: the shim calls do_step and the state methods itself (``shim.py``)
        self.direct_calls = register_direct_calls(self)

    def to_xml(self, model_options=None):
        """pythonfmu's model description (at build time), of the variables registered
        with it first (``SlaveCore.register``). pythonfmu takes each start value from a
        get of the variable, which FMI 2.0 refuses while instantiated (it gave 0 and "" for
        every parameter): the gets are answered as in initialization mode."""
        if not self.vars:
            self.core.register()
        phase, self.phase = self.phase, INITIALIZATION
        try:
            return super().to_xml(model_options or {})
        finally:
            self.phase = phase

    # --- hooks ------------------------------------------------------------------------
    def make_model(self):
        raise NotImplementedError

    def advance(self, current_time: float, step_size: float):
        raise NotImplementedError

    def publish(self):
        """Copy the model's outputs into the output variables."""

    def inputs_changed(self):
        """Called after a master set variables (direct-feedthrough slaves mark their
        outputs stale here: ``feedthrough.OutputsOnRead``)."""

    def lazy_outputs(self) -> tuple:
        """Names of the outputs whose values are not yet published for the state now (the
        slave publishes them when they are read); none by default."""
        return ()

    def share_outputs(self):
        """Publish the Real outputs into the shim's table (``published.py``) after they
        changed: valid where this slave's fmi2GetReal returns them unchanged, so all but the
        ``lazy_outputs``, and none outside the states that read or before there is a model
        (their reads stay the slave's, messages included)."""
        if self.core.model is None or self.phase not in READABLE:
            self.published.withhold()
        else:
            self.published.publish(self.core.values, self.lazy_outputs())

    # --- the calling sequence ---------------------------------------------------------
    def _allowed(self, call: str, *phases) -> bool:
        if self.phase in phases:
            return True
        self.core.reject(f"{call} is not allowed in state {self.phase} (FMI 2.0 allows it "
                         f"in {', '.join(phases)})")
        return False

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        if not self._allowed("fmi2SetupExperiment", INSTANTIATED):
            return
        if not math.isfinite(start_time):
            return self.core.reject(f"startTime must be finite, got {start_time!r}")
        if stop_time is not None and not stop_time >= start_time:
            return self.core.reject(f"stopTime must be >= startTime = {start_time!r}, "
                                    f"got {stop_time!r}")
        self.start_time = float(start_time)

    def enter_initialization_mode(self):
        if self._allowed("fmi2EnterInitializationMode", INSTANTIATED):
            self.phase = INITIALIZATION

    def exit_initialization_mode(self):
        if not self._allowed("fmi2ExitInitializationMode", INITIALIZATION):
            return
        self.core.build(self._initialized_model)
        if self.core.model is not None:
            self.phase = STEPPING
        self.share_outputs()

    def _initialized_model(self):
        """The model, with the outputs published from it (which may fail too)."""
        self.core.model = self.make_model()
        self.publish()
        return self.core.model

    def do_step(self, current_time, step_size):
        # the fast path: stepping, finite time, finite step >= 0 (comparisons are False
        # for NaN); anything else is refused below with its reason
        if not (self.phase == STEPPING and -_INF < current_time < _INF
                and 0.0 <= step_size < _INF):
            return self._refuse_step(current_time, step_size)
        try:
            self.advance(float(current_time), float(step_size))
            if not self.ADVANCE_PUBLISHES:
                self.share_outputs()
        except Exception as error:  # noqa: BLE001 - the FMU boundary (else fmi2Fatal)
            self.core.fail(f"fmi2DoStep failed: {type(error).__name__}: {error}")
            self.share_outputs()          # what the failed step left is what reads give
            return False
        return True

    def _refuse_step(self, current_time, step_size) -> bool:
        """Log why an fmi2DoStep is refused (False: the state is unchanged)."""
        if not self._allowed("fmi2DoStep", STEPPING):
            return False
        if not (math.isfinite(current_time) and math.isfinite(step_size) and step_size >= 0):
            self.core.reject("fmi2DoStep: currentCommunicationPoint must be finite and the "
                             "communication step size must be >= 0 and finite, got "
                             f"{current_time!r} and {step_size!r}; the state is unchanged")
        return False

    def terminate(self):
        if self._allowed("fmi2Terminate", STEPPING):
            self.phase = TERMINATED

    # --- values -----------------------------------------------------------------------
    def _lookup(self, call: str, vrs, kind: str):
        """The declared variables of ``vrs``, or None (logged) if one is unknown or not of
        FMI type ``kind``."""
        found = []
        for vr in vrs:
            var = self.core.declared.get(vr)
            if var is None:
                self.core.reject(f"{call}: unknown value reference {vr} (this FMU has "
                                 f"0..{len(self.core.declared) - 1})")
                return None
            if var.kind != kind:
                self.core.reject(f"{call}: variable {var.name!r} (value reference {vr}) is "
                                 f"a {var.kind}, not a {kind}")
                return None
            found.append(var)
        return found

    def _read(self, kind: str, vrs):
        """The values of ``vrs`` if the FMU is readable and all are known variables of FMI
        type ``kind``, else None (nothing logged): the fast path of every fmi2GetXXX."""
        if self.phase not in READABLE:
            return None
        key = (kind, *vrs)
        reader = self.core.readers.get(key)
        if reader is not None:
            return list(reader(self.core.values))
        names, values = self.core.names[kind], self.core.values
        try:
            found = [values[names[vr]] for vr in vrs]
        except KeyError:
            return None
        self.core.remember_reader(key, [names[vr] for vr in vrs])
        return found

    def _get(self, kind: str, vrs, zero):
        found = self._read(kind, vrs)
        if found is not None:
            return found
        call = f"fmi2Get{kind}"
        if self._allowed(call, *READABLE):
            self._lookup(call, vrs, kind)                # logs what is wrong
        return [zero] * len(vrs)

    def _set(self, kind: str, vrs, values):
        settable = self.core.settable(kind, self.phase)
        try:
            names = [settable[vr] for vr in vrs]
        except KeyError:                 # unknown, of another type, or not settable now
            return self._reject_set(kind, vrs, values)
        stored = self.core.values
        if kind == "Real":
            for value in values:
                if not -_INF < value < _INF:         # False for NaN
                    return self._reject_set(kind, vrs, values)
            stored.update(zip(names, values))
        else:
            for name, value in zip(names, values):
                stored[name] = bool(value) if kind == "Boolean" else value
        self.inputs_changed()

    def _reject_set(self, kind: str, vrs, values):
        """Log why an fmi2SetXXX is refused (nothing is set)."""
        call = f"fmi2Set{kind}"
        found = self._lookup(call, vrs, kind)
        for var, value in zip(found or (), values):
            if var.causality not in SETTABLE[self.phase]:
                return self.core.reject(_not_settable(call, var, self.phase))
            if not isinstance(value, _PYTHON[kind]) or (kind == "Real" and
                                                         not math.isfinite(value)):
                return self.core.reject(f"{call}: {var.name} must be a finite {kind}, got "
                                        f"{value!r}; nothing was set")

    def get_real(self, vrs):
        return self._get("Real", vrs, 0.0)

    def get_boolean(self, vrs):
        return self._get("Boolean", vrs, False)

    def get_string(self, vrs):
        return self._get("String", vrs, "")

    def get_integer(self, vrs):
        return self._get("Integer", vrs, 0)

    def set_real(self, vrs, values):
        self._set("Real", vrs, values)

    def set_boolean(self, vrs, values):
        self._set("Boolean", vrs, values)

    def set_string(self, vrs, values):
        self._set("String", vrs, values)

    def set_integer(self, vrs, values):
        self._set("Integer", vrs, values)


def _not_settable(call: str, var, phase: str) -> str:
    if var.causality in ("output", "local"):
        return f"{call}: {var.name} is {'an' if var.causality == 'output' else 'a'} " \
               f"{var.causality} variable: a master cannot set it"
    if var.causality == "parameter" and phase == STEPPING:
        return (f"{call}: parameter {var.name} is fixed: it can be set only before "
                f"fmi2ExitInitializationMode (state is {phase})")
    return f"{call}: {var.name} cannot be set in state {phase}"


def _one_path_entry(folder):
    """pythonfmu adds the resources folder to sys.path at every instantiation: keep one
    entry per folder (a sweep's instances would grow sys.path without bound)."""
    if folder and sys.path.count(folder) > 1:
        sys.path.remove(folder)


_namespaces = []    # one reference per run of an FMU's loader script (hold_namespace)


def hold_namespace(namespace: dict):
    """Called by an FMU's loader script each time it runs (``packaging/build.py``,
    ``loader_script``) with its module's dict: the reference pythonfmu 0.7 drops after
    every run without having taken it (kept for the process's life, 8 bytes each)."""
    _namespaces.append(namespace)


def _zero(kind):
    return {"Real": 0.0, "Boolean": False, "String": ""}[kind]


def bool_param(value) -> bool:
    """FMI Booleans arrive as bool or int."""
    return bool(value)
