"""The shared behaviour of the two beam slaves (DrivingBeam, PiezoBimorph).

The scripts in ``fmu_sources/`` subclass ``BeamFmu`` and only name their variables and
physics factory.
"""
import numpy as np

from ..physics import (BeamGeometry, BimorphGeometry, BeamSubsystem, ExternalBase, SineBase,
                       StructuralModel, driving_beam, piezo_bimorph)
from ..physics.subsystem import BASE, F
from ..physics.terms import term_count
from .derivatives import InterpolatingSlave, derivative_key
from .shim import armed_step, fits, fixed_order_products
from .slave_support import bool_param
from .variables import BEAM_DERIVATIVE_ORDER, BEAM_OUTPUT_DERIVATIVES

_SOURCES = ("values", "geometry")


def _source(values) -> str:
    source = values["parameters_from"]
    if source not in _SOURCES:
        raise ValueError(f"parameters_from must be one of {', '.join(_SOURCES)}, got {source!r}")
    return source


def driving_beam_from(values) -> BeamSubsystem:
    """Build the driving beam subsystem from the FMU's parameter values."""
    return _subsystem(driving_model_from(values), values)


def piezo_bimorph_from(values) -> BeamSubsystem:
    """Build the bimorph subsystem (with its RC load) from the FMU's parameter values."""
    return _subsystem(piezo_model_from(values), values)


def base_from(values):
    """The beam's base motion generator: an ExternalBase from z_base_start,
    zdot_base_start when the parameter external_base is set, else the internal sine of
    base_amplitude, base_frequency (the one home of that rule)."""
    if bool_param(values.get("external_base", False)):
        return ExternalBase(values.get("z_base_start", 0.0), values.get("zdot_base_start", 0.0))
    return SineBase(values["base_amplitude"], values["base_frequency"])


def _subsystem(model: StructuralModel, values) -> BeamSubsystem:
    return BeamSubsystem(model, base_from(values))


def driving_model_from(values) -> StructuralModel:
    """The driving beam's structural model from the FMU's parameter values (no stepping
    machinery: what a host needs for the natural frequency or the tip mass)."""
    v = values
    geometry = None
    if _source(v) == "geometry":
        geometry = BeamGeometry(v["length"], v["width"], v["thickness"], v["density"],
                                v["youngs_modulus"])
    return driving_beam(v["model"], damping_ratio=v["damping_ratio"],
                        base_excited=bool_param(v["base_excited"]), mass=v["mass"],
                        stiffness=v["stiffness"], geometry=geometry, tip_mass=v["tip_mass"],
                        base_correction=bool_param(v["base_correction"]))


def piezo_model_from(values) -> StructuralModel:
    """The bimorph's structural model (with its RC load) from the FMU's parameter values."""
    v = values
    geometry = None
    if _source(v) == "geometry":
        geometry = BimorphGeometry(v["length"], v["width"], v["piezo_thickness"],
                                   v["substrate_thickness"], v["piezo_density"],
                                   v["substrate_density"], v["piezo_youngs_modulus"],
                                   v["substrate_youngs_modulus"], v["d31"], v["permittivity_t"])
    return piezo_bimorph(v["model"], damping_ratio=v["damping_ratio"],
                         resistance=v["resistance"], base_excited=bool_param(v["base_excited"]),
                         backward_coupling=bool_param(v["backward_coupling"]), mass=v["mass"],
                         stiffness=v["stiffness"], coupling=v["coupling"],
                         capacitance=v["capacitance"], geometry=geometry,
                         tip_mass=v["tip_mass"],
                         base_correction=bool_param(v["base_correction"]))


_A_BASE_RATE = derivative_key("a_base")
#: the outputs of ``BeamSubsystem.outputs()``, in its order (a driving beam: the first 5)
_KINEMATICS = ("z", "zdot", "z_base", "zdot_base", "energy_stored", "voltage", "power")
#: the ledger outputs (published from the ledger when read: ``get_real``), in the order
#: ``_ledger_into`` gives them
_LEDGER_OUTPUTS = ("energy_dissipated", "work_base", "work_contact", "energy")


class BeamFmu(InterpolatingSlave):
    """pythonfmu slave of a beam; subclasses set ``VARIABLES`` and ``FACTORY``.

    A doStep publishes the kinematic outputs (a master reads z and zdot after every
    step), into the values and, packed as computed, into the shim's table
    (``published.py``). The ledger outputs of a step of a new length are ``ledger_stale``
    (invalid in the table): published by the first read that asks for one of them, when
    the subsystem's lazy ledger makes that length's Gram matrices (event location tries
    many lengths, reads z and zdot and rolls back). A state saved in stepComplete keeps them
    pending (and invalid in its table); its reference form, and a saved state outside
    stepComplete, has them published.
    """

    VARIABLES = ()
    FACTORY = None
    INTERPOLATED = ("a_base",)
    PUBLISHED_FIRST = _KINEMATICS + _LEDGER_OUTPUTS     # packed as computed
    ADVANCE_PUBLISHES = True
    ledger_stale = False    # the ledger outputs are not those of the state

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        names = self.core.names["Real"]
        self._ledger_vrs = frozenset(vr for vr, name in names.items() if name in _LEDGER_OUTPUTS)
        self._electric = "voltage" in self.core.values
        self._ledger_names = tuple(n for n in _LEDGER_OUTPUTS if n in self.core.values)
        kinematics = self._kinematics = _KINEMATICS[:7 if self._electric else 5]
        self._pack_kinematics = self.published.packer(kinematics)
        self._pack_ledger = self.published.packer(self._ledger_names)
        self._pack_step = self.published.packer(kinematics + self._ledger_names)
        self._mark_ledger = self.published.marker(self._ledger_names)
        #: the shim's armed repeated step: None without it or direct calls
        self._armed = armed_step(self) if self.direct_calls else None
        self._armed_model = None    # the model the shim is programmed for (``_program``)
        self._programmed = None     # the model ``_program`` last looked at
        #: f_contact's value reference: a set of it to the held value keeps the shim armed
        self._force_vr = next(vr for vr, name in self.core.names["Real"].items()
                              if name == "f_contact")
        if self._armed is not None:
            # numpy views of the struct: a ctypes field write costs about 1 us here
            a, view = self._armed, lambda kind, count, field: np.frombuffer(
                self._armed, kind, count, getattr(type(self._armed), field).offset)
            self._armed_flags = view(np.int32, 2, "armed")           # armed, stepped
            self._armed_scalars = view(np.float64, 3, "h")           # h, time, force
            self._armed_y = view(np.float64, len(a.y), "y")
            self._armed_ledger = view(np.float64, len(a.ledger), "ledger")

    def make_model(self):
        v = self.core.values
        sub = self.FACTORY(v)
        sub.set_initial(self.start_time, v["z_start"], v["zdot_start"], v.get("voltage_start", 0.0))
        # with a shim every step's products are its own, armed or not: the slave's steps
        # then have the bits of the shim's armed steps (numpy's dot adds in another order)
        products = fixed_order_products(self, sub.size, len(sub.lti.form_names))
        sub.lti.use_fixed_order(products)
        self._fixed_order = products is not None
        return sub

    def _program(self, sub):
        """Write ``sub``'s generator and outputs into the shim's Armed struct, and the
        address of the buffer the armed P(h) is copied into (``_arm``); nothing for a
        model that does not fit the struct (``shim.fits``), an external base or products
        not the shim's: never armed. Made at the first step that could arm, for the model
        then in use (fmi2SetFMUstate may build a model and then refuse the state)."""
        self._programmed, self._armed_model = sub, None
        if sub.base.external or not self._fixed_order:
            return
        a, n, forms = self._armed, sub.size, len(sub.lti.form_names)
        sums, output_w = sub.output_sums()
        kinematics = self._kinematics
        if not fits(n, forms, sums, len(kinematics)):
            return
        a.armed = a.stepped = 0
        self._armed_stack, self._armed_keep = np.empty(((forms + 1) * n, n)), None
        a.phi = self._armed_stack.ctypes.data               # P(h) = [Phi; the Gram stack]
        a.grams = a.phi + 8 * n * n
        a.n, a.forms, a.force_index, a.generator_index = n, forms, F, BASE
        a.force_vr = self._force_vr
        a.omega = sub.omega
        generator, motion = sub.base.terms()
        a.generator[:], a.motion[:] = generator, motion
        a.entries = len(sums)
        a.terms[:term_count(sums)] = [term for terms in sums for term in terms]
        a.entry_terms[:len(sums)] = [len(terms) for terms in sums]
        a.outputs = len(kinematics)
        for o, name in enumerate(kinematics):
            a.output_entry[o], a.output_slot[o] = output_w[o], self.published.slot[name]
        # the forms are in the order of the ledger outputs (``_ledger_into``)
        for f, name in enumerate(self._ledger_names):
            a.ledger_slot[f] = self.published.slot[name]
        self._armed_model = sub

    def _arm(self, sub, force: float, h: float):
        """Arm the shim with the step just made (module doc of status_shim.c)."""
        if sub is not self._programmed:
            self._program(sub)
        if self._armed_model is not sub:
            return
        stack = sub.lti.armed_matrices(h)
        if stack is None:
            return
        if stack is not self._armed_keep:           # copied where the shim reads it
            self._armed_stack[...] = self._armed_keep = stack
        y, time, ledger = sub.armed_values()
        self._armed_y[:len(y)] = y
        self._armed_ledger[:len(ledger)] = ledger
        self._armed_scalars[:] = h, time, force
        self._armed_flags[:] = 1, 0

    def _armed_sync(self):
        """Take back the state the shim's armed steps reached (the shim calls it)."""
        sub = self.core.model
        sub.resume(self._armed_y[:sub.size], float(self._armed_scalars[1]),
                   self._armed_ledger[:len(sub.lti.form_names)].tolist())
        v = self.core.values
        _kinematics_into(v, sub, self._electric)
        _ledger_into(v, sub.ledger_totals(), self._electric)

    def advance(self, current_time, step_size):
        sub, v = self.core.model, self.core.values
        sub.time = current_time          # the master's clock is authoritative
        impulse, v["impulse"] = v["impulse"], 0.0
        if sub.base.external:
            # the input polynomial of this step
            sub.set_base_input(*self.take_input("a_base"))   # ValueError: fails the step
        if impulse:
            sub.apply_impulse(float(impulse))
        electric = self._electric
        if sub.step(step_size, float(v["f_contact"])):
            # a length whose integrals wait: the ledger outputs stay invalid in the table
            self._pack_kinematics(*_kinematics_into(v, sub, electric))
            if not self.ledger_stale:
                self.ledger_stale = True
                self._mark_ledger(False)
        else:
            self._pack_step(*_kinematics_into(v, sub, electric),
                            *_ledger_into(v, sub.ledger_totals(), electric))
            if self.ledger_stale:
                self.ledger_stale = False
                self._mark_ledger(True)
            if self._armed is not None:
                self._arm(sub, float(v["f_contact"]), step_size)

    def get_real(self, vrs, *args):
        if self.ledger_stale and not self._ledger_vrs.isdisjoint(vrs):
            self._publish_ledger()
        found = self._read("Real", vrs)       # the base's get_real, without its call
        return found if found is not None else self._get_real_or_derivatives(vrs, *args)

    def publish(self):
        """Copy all of the subsystem's outputs into the output variables."""
        self.core.values["m_eff"] = self.core.model.model.effective_tip_mass
        self._pack_kinematics(*_kinematics_into(self.core.values, self.core.model,
                                                self._electric))
        self._publish_ledger()

    def _publish_ledger(self):
        self._pack_ledger(*_ledger_into(self.core.values, self.core.model.ledger_totals(),
                                        self._electric))
        if self.ledger_stale:
            self.ledger_stale = False
            self._mark_ledger(True)

    def lazy_outputs(self) -> tuple:
        return _LEDGER_OUTPUTS if self.ledger_stale else ()

    def output_derivatives(self, asked) -> list:
        """All derivatives of one fmi2GetRealOutputDerivatives call from one evaluation: the
        order-th time derivative of z or zdot (order 1..BEAM_DERIVATIVE_ORDER), exact from
        the state and the inputs held over the next step (f_contact, a_base and its
        derivative), before an impulse that the next doStep applies; None otherwise."""
        values = self._tip_derivatives() if self.core.model is not None else None
        return [values[order - (name == "z")] if values is not None and name in
                BEAM_OUTPUT_DERIVATIVES and 1 <= order <= BEAM_DERIVATIVE_ORDER else None
                for name, order in asked]

    def _tip_derivatives(self):
        """[z', z'', ...] up to zdot's highest order, computed once per state and inputs (a
        master asks for all orders of both outputs in one call)."""
        sub, v = self.core.model, self.core.values
        base = sub.base
        # the model is part of the key: fmi2SetFMUstate may rebuild it with other parameters
        key = (sub, sub.time, *sub.state_values(), v["f_contact"], base.external and (
            v["a_base"], v[_A_BASE_RATE], *base.motion(sub.time)))
        memo = getattr(self, "_derivative_memo", None)
        if memo is None or memo[0] != key:
            base_input = ((float(v["a_base"]), float(v[_A_BASE_RATE]))
                          if base.external else None)
            memo = self._derivative_memo = (key, sub.tip_derivatives(
                BEAM_DERIVATIVE_ORDER + 1, float(v["f_contact"]), base_input).tolist())
        return memo[1]

    # --- FMU states (fmu_state.FmuStates) --------------------------------------------
    def settle_outputs(self):
        if self.ledger_stale:
            self._publish_ledger()    # a saved state's last step is history: settled once

    def settle_before_snapshot(self):
        """Nothing: a snapshot carries the pending step (the subsystem's snapshot holds it,
        ``slave_snapshot`` says the ledger outputs wait), so its Gram part is made only
        where the ledger is read, or stepped on, from it."""

    def slave_state(self) -> dict:
        return self.core.model.get_state()

    def restore_slave_state(self, state):
        self.core.model.set_state(state)
        self.ledger_stale = False     # the restored values are its outputs

    def slave_snapshot(self):
        return self.core.model.snapshot(), self.ledger_stale

    def restore_slave_snapshot(self, snapshot):
        state, self.ledger_stale = snapshot
        self.core.model.restore(state)

    def reference_of(self, model, snapshot, values) -> dict:
        state, stale = snapshot
        reference = model.state_of(state)         # its pending integrals added
        if stale:
            ledger = reference["ledger"]
            _ledger_into(values, [ledger[name] for name in model.lti.form_names],
                         self._electric)
        return reference


def _kinematics_into(values: dict, sub, electric: bool) -> tuple:
    """z, zdot, the base motion, the stored energy (and voltage, power) of ``sub`` into
    ``values`` (one evaluation of the base motion), and returned in ``_KINEMATICS`` order.
    (Assigned by name: three times faster than ``values.update(zip(...))`` here.)"""
    v = values
    out = (v["z"], v["zdot"], v["z_base"], v["zdot_base"], v["energy_stored"], voltage,
           power) = sub.outputs()
    if not electric:
        return out[:5]
    v["voltage"], v["power"] = voltage, power
    return out


def _ledger_into(values: dict, totals, electric: bool):
    """The ledger outputs into ``values`` from a subsystem's ``ledger_totals`` (the forms'
    order is that of ``_LEDGER_OUTPUTS``, energy being energy_harvested), and returned."""
    v = values
    if electric:
        (v["energy_dissipated"], v["work_base"], v["work_contact"], v["energy"]) = totals
    else:
        (v["energy_dissipated"], v["work_base"], v["work_contact"]) = totals
    return totals
