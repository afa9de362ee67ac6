"""The shared behaviour of the two beam slaves (DrivingBeam, PiezoBimorph).

The scripts in ``fmu_sources/`` subclass ``BeamFmu`` and only name their variables and
physics factory.
"""
from ..physics import (BeamGeometry, BimorphGeometry, BeamSubsystem, ExternalBase,
                       driving_beam, piezo_bimorph)
from .derivatives import InterpolatingSlave, derivative_key
from .slave_support import bool_param
from .variables import BEAM_DERIVATIVE_ORDER, BEAM_OUTPUT_DERIVATIVES

_SOURCES = ("values", "geometry")


def _source(values) -> str:
    source = values["parameters_from"]
    if source not in _SOURCES:
        raise ValueError(f"parameters_from must be one of {', '.join(_SOURCES)}, got {source!r}")
    return source


def external_base_from(values):
    """An ExternalBase when the parameter external_base is set, else None (internal sine)."""
    if not bool_param(values.get("external_base", False)):
        return None
    return ExternalBase(values.get("z_base_start", 0.0), values.get("zdot_base_start", 0.0))


def driving_beam_from(values) -> BeamSubsystem:
    """Build the driving beam subsystem from the FMU's parameter values."""
    v = values
    geometry = None
    if _source(v) == "geometry":
        geometry = BeamGeometry(v["length"], v["width"], v["thickness"], v["density"],
                                v["youngs_modulus"])
    model = driving_beam(v["model"], damping_ratio=v["damping_ratio"],
                         base_excited=bool_param(v["base_excited"]), mass=v["mass"],
                         stiffness=v["stiffness"], geometry=geometry, tip_mass=v["tip_mass"],
                         base_correction=bool_param(v["base_correction"]))
    return BeamSubsystem(model, v["base_amplitude"], v["base_frequency"], external_base_from(v))


def piezo_bimorph_from(values) -> BeamSubsystem:
    """Build the bimorph subsystem (with its RC load) from the FMU's parameter values."""
    v = values
    geometry = None
    if _source(v) == "geometry":
        geometry = BimorphGeometry(v["length"], v["width"], v["piezo_thickness"],
                                   v["substrate_thickness"], v["piezo_density"],
                                   v["substrate_density"], v["piezo_youngs_modulus"],
                                   v["substrate_youngs_modulus"], v["d31"], v["permittivity_t"])
    model = piezo_bimorph(v["model"], damping_ratio=v["damping_ratio"],
                          resistance=v["resistance"], base_excited=bool_param(v["base_excited"]),
                          backward_coupling=bool_param(v["backward_coupling"]), mass=v["mass"],
                          stiffness=v["stiffness"], coupling=v["coupling"],
                          capacitance=v["capacitance"], geometry=geometry,
                          tip_mass=v["tip_mass"],
                          base_correction=bool_param(v["base_correction"]))
    return BeamSubsystem(model, v["base_amplitude"], v["base_frequency"], external_base_from(v))


class BeamFmu(InterpolatingSlave):
    """pythonfmu slave of a beam; subclasses set ``VARIABLES`` and ``FACTORY``."""

    VARIABLES = ()
    FACTORY = None
    INTERPOLATED = ("a_base",)

    def make_model(self):
        v = self.core.values
        sub = self.FACTORY(v)
        sub.set_initial(self.start_time, v["z_start"], v["zdot_start"], v.get("voltage_start", 0.0))
        return sub

    def advance(self, current_time, step_size):
        sub, v = self.core.model, self.core.values
        sub.time = current_time          # the master's clock is authoritative
        impulse, v["impulse"] = v["impulse"], 0.0
        if sub.base.external:
            # the input polynomial of this step; its derivative applies to this step only
            key = derivative_key("a_base")
            slope, v[key] = float(v[key]), 0.0
            sub.set_base_input(float(v["a_base"]), slope)   # ValueError: fails the step
        if impulse:
            sub.apply_impulse(float(impulse))
        sub.step(step_size, float(v["f_contact"]))
        self.publish()

    def publish(self):
        """Copy the subsystem's outputs into the output variables (one evaluation of the
        base motion; called after every doStep)."""
        sub, v = self.core.model, self.core.values
        ledger = sub.ledger
        z, zdot, zb, zbd, e = sub.kinematics()
        v["z"], v["zdot"], v["z_base"], v["zdot_base"], v["energy_stored"] = z, zdot, zb, zbd, e
        v["m_eff"] = sub.model.effective_tip_mass
        v["energy_dissipated"] = ledger["energy_dissipated"]
        v["work_base"] = ledger["work_base"]
        v["work_contact"] = ledger["work_contact"]
        if "voltage" in v:
            v["voltage"], v["power"] = sub.voltage, sub.power
            v["energy"] = ledger["energy_harvested"]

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
        x, base = sub.x, sub.base
        # the model is part of the key: fmi2SetFMUstate may rebuild it with other parameters
        key = (sub, sub.time, x[0], x[1], x[2], v["f_contact"], base.external and (
            v["a_base"], v[derivative_key("a_base")], *base.motion(sub.time)))
        memo = getattr(self, "_derivative_memo", None)
        if memo is None or memo[0] != key:
            base_input = ((float(v["a_base"]), float(v[derivative_key("a_base")]))
                          if base.external else None)
            memo = self._derivative_memo = (key, sub.tip_derivatives(
                BEAM_DERIVATIVE_ORDER + 1, float(v["f_contact"]), base_input).tolist())
        return memo[1]

    def slave_state(self) -> dict:
        return self.core.model.get_state()

    def restore_slave_state(self, state):
        self.core.model.set_state(state)
