"""What the three pythonfmu slaves share: registering the declared variables, full and
JSON-safe state handling, and turning bad parameters into an fmi2Error.

pythonfmu maps any Python exception to fmi2Fatal, and its ``_get_fmu_state`` keeps
references to registered variables only. The core below therefore never raises into the
wrapper: a rejected parameter is logged with status error and sets ``error_flag``, which the
FMU's binary shim (``fmu_sources/shim``) turns into fmi2Error; and the state it saves is a
deep, JSON-safe copy of everything that evolves.
"""
from pythonfmu import Boolean, Real, String
from pythonfmu.enums import Fmi2Causality, Fmi2Status, Fmi2Variability

_TYPES = {"Real": Real, "Boolean": Boolean, "String": String}


class SlaveCore:
    """Holds the values of the declared variables (``piezofmu.fmi.variables``) of a slave."""

    def __init__(self, slave, variables, on_set=None):
        self.slave = slave
        self.on_set = on_set       # called after any variable is set (direct feedthrough)
        self.values = {}
        self.model = None          # the physics object, built at exit_initialization_mode
        for var in variables:
            self.values[var.name] = var.start if var.start is not None else _zero(var.kind)
            kwargs = dict(causality=getattr(Fmi2Causality, var.causality),
                          variability=getattr(Fmi2Variability, var.effective_variability),
                          description=var.description,
                          getter=self._getter(var.name), setter=self._setter(var.name))
            if var.start is not None:
                kwargs["start"] = var.start
            slave.register_variable(_TYPES[var.kind](var.name, **kwargs))

    def _getter(self, name):
        return lambda: self.values[name]

    def _setter(self, name):
        def set_value(value):
            self.values[name] = value
            if self.on_set is not None:
                self.on_set()
        return set_value

    def fail(self, message: str):
        """Record an error: log it with status error and raise the error flag."""
        self.values["error_flag"] = True
        self.slave.log(message, Fmi2Status.error)

    @property
    def failed(self) -> bool:
        return bool(self.values["error_flag"])

    def can_step(self, step_size) -> bool:
        """False (after logging why, for a negative step) unless a doStep may run."""
        if self.failed or self.model is None:
            return False
        if step_size < 0.0:
            self.fail(f"communication step size must be >= 0, got {step_size!r}")
            return False
        return True

    def build(self, factory):
        """Call ``factory()`` to build the physics; a ValueError becomes an FMU error."""
        try:
            self.model = factory()
        except ValueError as error:
            self.fail(f"{self.slave.instance_name}: invalid parameter: {error}")

    def get_state(self, physics_state=None) -> dict:
        """JSON-safe copy of the variable values and the physics state.

        The values are immutable scalars, so a shallow copy of the dict is a full copy;
        ``physics_state`` must already be a fresh copy (BeamSubsystem.get_state makes one).
        """
        return {"values": dict(self.values), "physics": physics_state}

    def set_state(self, state: dict):
        """Restore the variable values; returns the physics part for the caller to restore."""
        self.values = dict(state["values"])
        return state["physics"]


def _zero(kind):
    return {"Real": 0.0, "Boolean": False, "String": ""}[kind]


def bool_param(value) -> bool:
    """FMI Booleans arrive as bool or int."""
    return bool(value)
