"""FMU states (FMI 2.0, section 2.1.8): fmi2GetFMUstate, fmi2SetFMUstate, serialization.

Two forms of a state:
  * the reference form, a JSON-safe dict {"format", "fmu", "phase", "start_time",
    "values", "slave"}: what serialization writes, what deserialization gives, and what
    fmi2GetFMUstate returns outside stepComplete. fmi2SetFMUstate checks everything in it
    (format, owner, variable names), rebuilds the physics where the parameters differ from
    the instance's, and leaves the FMU as it was if anything fails;
  * a ``Snapshot``, what fmi2GetFMUstate returns in stepComplete: an immutable tuple of
    references (no conversion, no copy of the physics) that remembers the instance that
    made it and the model object it stepped. A master's rollback restores it on the fast
    path; anywhere else (serialization, another instance, a model rebuilt since) it is
    first turned into its reference form, so that every check and message applies.

The fast path relies on the model object: it is built anew at fmi2ExitInitializationMode
and by a restore of a reference form whose parameters differ, and parameters are fixed in
stepComplete, where snapshots are made. The same model object means the same parameters.
"""
import json

STATE_FORMAT = 1
STEPPING = "stepComplete"


class Snapshot(tuple):
    """(owner, phase, start_time, values, model, slave snapshot, published): a state
    saved by ``owner`` in stepComplete (module doc). ``values`` is a copy of the values
    dict, never written; ``slave`` is the slave's ``slave_snapshot()``; ``published`` the
    shim's table then (``published.PublishedTable.saved``)."""

    __slots__ = ()

    def reference_form(self) -> dict:
        """The state as the reference (JSON-safe) dict."""
        owner, phase, start_time, values, model, slave, _ = self
        values = dict(values)       # the reference's own copy (reference_of may fill it)
        return _reference(owner, phase, start_time, values,
                          owner.reference_of(model, slave, values))


def _reference(owner, phase, start_time, values, slave) -> dict:
    """The reference form of a state of ``owner`` (``slave``: its slave state or None;
    ``values``: a copy of the values dict, kept as it is)."""
    return {"format": STATE_FORMAT, "fmu": owner.state_owner(), "phase": phase,
            "start_time": start_time, "values": values, "slave": slave}


class FmuStates:
    """Mixin of ``slave_support.FmiSlave``: the FMU-state calls of pythonfmu's Fmi2Slave.

    Hooks of the slaves: ``slave_state()`` / ``restore_slave_state(dict)`` (the JSON-safe
    reference form), and, for the fast path, ``slave_snapshot()`` /
    ``restore_slave_snapshot(snapshot)`` / ``reference_of(model, snapshot, values)`` (by
    default the reference form itself: a slave whose ``slave_state()`` returns a new dict
    of immutable values needs nothing else), and ``settle_outputs`` /
    ``settle_before_snapshot`` for outputs published lazily.
    """

    def settle_outputs(self):
        """Publish outputs that a slave computes lazily (read, saved or fallen back to
        must be the values of the state now); nothing by default."""

    def settle_before_snapshot(self):
        """Before a ``Snapshot`` is made: settle what it cannot carry (by default all that
        is lazy: ``settle_outputs``)."""
        self.settle_outputs()

    def slave_state(self) -> dict:
        return {}

    def restore_slave_state(self, state: dict):
        pass

    def slave_snapshot(self):
        return self.slave_state()

    def restore_slave_snapshot(self, snapshot):
        self.restore_slave_state(snapshot)

    def reference_of(self, model, snapshot, values) -> dict:
        """The reference form of a ``slave_snapshot()`` taken with ``model``; ``values``
        (a copy of the snapshot's) gets the outputs the snapshot left pending (none by
        default: ``settle_before_snapshot`` settles them all)."""
        return snapshot

    def state_owner(self) -> str:
        """Which FMU (model and build) a state belongs to."""
        return f"{type(self).__name__}/{__name__.split('.')[0]}"

    # --- fmi2GetFMUstate ----------------------------------------------------------------
    def _get_fmu_state(self):
        core = self.core
        if self.phase != STEPPING or core.model is None:
            self.settle_outputs()
            return self._reference_state()
        self.settle_before_snapshot()
        return Snapshot((self, self.phase, self.start_time, dict(core.values), core.model,
                         self.slave_snapshot(), self.published.saved()))

    def _reference_state(self) -> dict:
        return _reference(self, self.phase, self.start_time, dict(self.core.values),
                          self.slave_state() if self.core.model is not None else None)

    # --- fmi2SetFMUstate ----------------------------------------------------------------
    def _set_fmu_state(self, state):
        if type(state) is Snapshot and state[0] is self and state[4] is self.core.model:
            return self._restore_snapshot(state)
        if type(state) is Snapshot:             # another instance's, or an older model's
            state = state.reference_form()
        self._restore_reference(state)
        self.share_outputs()                    # the values restored (or kept)

    def _restore_snapshot(self, state: Snapshot):
        """The fast path: a snapshot of this instance and its model now. It skips the
        checks of the reference form (the state is this instance's own, made by
        ``_get_fmu_state``) and the comparison of the parameters (same model object, same
        parameters); nothing in it can fail, so nothing needs to be
        kept for a way back."""
        _, self.phase, self.start_time, values, _, slave, published = state
        self.core.values = dict(values)
        self.restore_slave_snapshot(slave)
        self.published.restore(published)       # the table as it was with these values

    def _restore_reference(self, state):
        """The reference path: every check, the physics rebuilt where the parameters
        differ, and the FMU left unchanged if the state cannot be restored."""
        problem = self._state_problem(state)
        if problem:
            return self.core.reject(f"fmi2SetFMUstate: {problem}; the FMU is unchanged")
        self.settle_outputs()     # the values it falls back to, if the state is refused
        before = (self.core.values, self.phase, self.start_time, self.core.model,
                  self.slave_state() if self.core.model is not None else None)
        try:
            model, old = self.core.model, self.core.values
            self.core.values = dict(state["values"])
            self.phase, self.start_time = state["phase"], state["start_time"]
            # The physics is rebuilt from the restored parameters where they differ from the
            # instance's own (a fresh instance with defaults restoring a serialized state);
            # with the same parameters the model is kept (rebuilding costs about a
            # millisecond, and the propagators cached per step length go too).
            self.core.model = None
            if state["slave"] is not None:
                parameters = self.core.parameter_values
                same = model is not None and parameters(self.core.values) == parameters(old)
                self.core.model = model if same else self.make_model()
                self.restore_slave_state(state["slave"])
        except Exception as error:  # noqa: BLE001 - a damaged state; else fmi2Fatal
            self.core.values, self.phase, self.start_time, self.core.model, slave = before
            if slave is not None:
                self.restore_slave_state(slave)
            self.core.reject(f"fmi2SetFMUstate: the state cannot be restored "
                             f"({type(error).__name__}: {error}); the FMU is unchanged")

    def _state_problem(self, state) -> str:
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            reason = state.get("invalid") if isinstance(state, dict) else None
            return reason or "not an FMU state of piezofmu"
        if state.get("fmu") != self.state_owner():
            return f"the state belongs to {state.get('fmu')!r}, not to {self.state_owner()!r}"
        saved = state.get("values")
        if isinstance(saved, dict) and saved.keys() == self.core.values.keys():
            return ""                    # the names this instance has now
        declared = {v.name for v in self.core.declared.values()}
        if not isinstance(saved, dict) or not declared <= set(saved) or any(
                name not in declared and not name.startswith("der(") for name in saved):
            return "the state's variables are not this FMU's"     # der(x): input derivatives
        return ""

    # --- serialization (pythonfmu calls these on the class) ---------------------------
    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        if type(state) is Snapshot:
            state = state.reference_form()
        return json.dumps(state).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        """Parse serialized bytes; what is no state becomes a marker that fmi2SetFMUstate
        rejects (a static method cannot log, and an exception would be fmi2Fatal)."""
        try:
            state = json.loads(bytes(data).decode("utf-8"))
        except (UnicodeDecodeError, ValueError):
            return {"invalid": "the serialized bytes are no FMU state of piezofmu"}
        return state if isinstance(state, dict) else {"invalid": "not an FMU state"}
