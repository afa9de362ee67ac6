"""The shared behaviour of the two beam slaves (DrivingBeam, PiezoBimorph).

The scripts in ``fmu_sources/`` subclass ``BeamFmu`` and only name their variables and
physics factory.
"""
from pythonfmu import Fmi2Slave

from ..physics import (BeamGeometry, BimorphGeometry, BeamSubsystem, ExternalBase,
                       driving_beam, piezo_bimorph)
from .derivatives import DerivativeChannel, derivative_key
from .slave_support import SlaveCore, bool_param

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


class BeamSlave:
    """Slave behaviour over a ``SlaveCore``: init, exact doStep, outputs, state."""

    def __init__(self, slave, variables, factory):
        self.core = SlaveCore(slave, variables)
        self.factory = factory
        self.start_time = 0.0

    def setup_experiment(self, start_time):
        self.start_time = float(start_time)

    def exit_initialization_mode(self):
        v = self.core.values
        self.core.build(lambda: self._initialised(self.factory(v)))
        self.publish()

    def _initialised(self, sub):
        v = self.core.values
        sub.set_initial(self.start_time, v["z_start"], v["zdot_start"], v.get("voltage_start", 0.0))
        return sub

    def do_step(self, current_time, step_size) -> bool:
        if not self.core.can_step(step_size):
            return False
        sub, v = self.core.model, self.core.values
        sub.time = float(current_time)   # the master's clock is authoritative
        impulse, v["impulse"] = float(v["impulse"]), 0.0
        if sub.base.external:
            # the input polynomial of this step; its derivative applies to this step only
            key = derivative_key("a_base")
            slope, v[key] = float(v[key]), 0.0
            try:
                sub.set_base_input(float(v["a_base"]), slope)
            except ValueError as error:
                self.core.fail(f"{self.core.slave.instance_name}: {error}")
                return False
        sub.apply_impulse(impulse)
        sub.step(float(step_size), float(v["f_contact"]))
        self.publish()
        return True

    def publish(self):
        """Copy the subsystem's outputs into the output variables."""
        sub, v = self.core.model, self.core.values
        if sub is None:
            return
        zb, zbd = sub.base_motion()
        v.update(z=sub.z, zdot=sub.zdot, m_eff=sub.model.effective_tip_mass, z_base=zb,
                 zdot_base=zbd, energy_stored=sub.stored_energy(),
                 energy_dissipated=sub.ledger["energy_dissipated"],
                 work_base=sub.ledger["work_base"], work_contact=sub.ledger["work_contact"])
        if "voltage" in v:
            v.update(voltage=sub.voltage, power=sub.power,
                     energy=sub.ledger["energy_harvested"])

    def get_state(self) -> dict:
        sub = self.core.model
        return self.core.get_state(sub.get_state() if sub is not None else None)

    def set_state(self, state):
        physics = self.core.set_state(state)
        if physics is not None and self.core.model is not None:
            self.core.model.set_state(physics)


class BeamFmu(DerivativeChannel, Fmi2Slave):
    """pythonfmu slave of a beam; subclasses set ``VARIABLES`` and ``FACTORY``."""

    VARIABLES = ()
    FACTORY = None
    INTERPOLATED = ("a_base",)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.beam = BeamSlave(self, self.VARIABLES, self.FACTORY)
        self.core = self.beam.core
        self.declare_input_derivatives()

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.beam.setup_experiment(start_time)

    def exit_initialization_mode(self):
        self.beam.exit_initialization_mode()

    def do_step(self, current_time, step_size):
        return self.beam.do_step(current_time, step_size)

    def _get_fmu_state(self):
        return self.beam.get_state()

    def _set_fmu_state(self, state):
        self.beam.set_state(state)
