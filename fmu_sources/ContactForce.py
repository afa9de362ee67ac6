"""ContactForce FMU: compliant (Hunt-Crossley) contact between the two tips.

For co-simulation tools without master-level impact events (the SSP export,
``piezofmu.packaging.ssp``): the contact is a stiff, damped spring F = k_c d^n (1 + chi d') between
the lower (driving) and upper (piezo) tip, chi = alpha(e) / u0 from the configured
restitution and the approach speed u0 latched at contact onset. The equations are in
``piezofmu.physics.compliant_contact``.

Direct feedthrough: the outputs follow the inputs as soon as they are set.

Timing (``extrapolate_inputs``, ``output_lead``). A fixed-step master holds the force it
reads at a communication point over the whole next step, so the force it should read is
that of the middle of that step. With h the length of the last doStep, the penetration is
extrapolated with its rate from the time the tip inputs were set, and the outputs are

    penetration at the FMU's time,  forces at the FMU's time + output_lead * h

(output_lead = 0.5 by default). For a master that sets the inputs and reads the forces
before stepping the beams (Gauss-Seidel) that is h/2 ahead of the inputs; for a Jacobi
master such as libcosim's fixed-step algorithm, which hands the outputs of one step to the
beams for the next, the inputs are one step old when the outputs are read after the doStep,
and the forces are those 1.5 h after them, again the middle of the step they are held over.
Without this the force lags the motion by h/2 (Gauss-Seidel) or 3h/2 (Jacobi), which feeds
energy into every contact. Measured with libcosim on examples/model1_bounce.toml
(k_c = 1e8 N/m^1.5, h = 4 us, about 40 steps per contact, 0.3 s): harvested power 14 %
above the orchestrator's with the inputs held, 4 % with output_lead = 0, 0.04 % with 0.5.

State: whether a contact is in progress and its latched u0, taken at the start of each
doStep from the inputs (extrapolated to that time, never ahead of it).

Cost: a host sets the four tip inputs before every doStep (libcosim: one fmi2SetReal), so
the outputs that follow the inputs are computed when they are next read (or the state is
saved), not at every set (``piezofmu.fmi.feedthrough``): once per communication step
instead of twice.
"""
from piezofmu.fmi.feedthrough import OutputsOnRead
from piezofmu.fmi.slave_support import FmiSlave, bool_param
from piezofmu.fmi.variables import CONTACT_FORCE
from piezofmu.physics import CompliantContact, ContactPoint
from piezofmu.physics.checks import non_negative

_PARAMETERS = ("stiffness", "exponent", "restitution", "rest_gap", "min_approach_speed")
_EVOLVING = ("time", "input_time", "last_step", "latched")


class ContactForce(OutputsOnRead, FmiSlave):
    description = "Compliant Hunt-Crossley contact between the driving and the piezo tip"
    VARIABLES = CONTACT_FORCE

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0          # the FMU's time: start time, then the end of each doStep
        self.input_time = 0.0    # when the inputs were last set
        self.last_step = 0.0     # length of the last doStep (s)
        self.latched = None      # u0 (m/s) of the contact in progress, None when apart
        self.extrapolate = self.lead = None          # the parameters, set by make_model

    def make_model(self):
        v = self.core.values
        self.time = self.input_time = self.start_time
        self.extrapolate = bool_param(v["extrapolate_inputs"])
        self.lead = non_negative("output_lead", v["output_lead"])
        return CompliantContact(**{name: v[name] for name in _PARAMETERS})

    def advance(self, current_time, step_size):
        self.time = current_time
        inputs = self._inputs()
        self.latched = self._evaluate(inputs, self.time)[1]   # commit the contact state at t
        self.time += step_size
        self.last_step = step_size
        self._publish(inputs)

    def inputs_changed(self):
        self.input_time = self.time
        self.mark_stale()

    def _inputs(self) -> ContactPoint:
        """Penetration and rate at the inputs' time."""
        v = self.core.values
        return self.core.model.point(float(v["z_lower"]), float(v["zdot_lower"]),
                                     float(v["z_upper"]), float(v["zdot_upper"]))

    def _at(self, inputs: ContactPoint, time: float) -> ContactPoint:
        """The inputs' point extrapolated to ``time`` (with extrapolate_inputs)."""
        if self.extrapolate and time != self.input_time:
            return ContactPoint(inputs.penetration + (time - self.input_time) * inputs.rate,
                                inputs.rate)
        return inputs

    def _evaluate(self, inputs: ContactPoint, time: float):
        """(force, u0) at ``time`` from the inputs and the committed contact state."""
        if not bool_param(self.core.values["engaged"]):
            return 0.0, None
        point = self._at(inputs, time)
        u0 = self.core.model.approach_speed(point, self.latched)
        return self.core.model.force(point, u0), u0

    def publish(self):
        self._publish(self._inputs())

    def _publish(self, inputs: ContactPoint):
        lead = self.lead * self.last_step if self.extrapolate else 0.0
        point = self._at(inputs, self.time)
        force = self._evaluate(inputs, self.time + lead)[0]
        self.core.values.update(f_upper=force, f_lower=-force, penetration=point.penetration,
                                penetration_rate=point.rate)
        self.stale = False

    def slave_state(self):
        return {name: getattr(self, name) for name in _EVOLVING}

    def restore_slave_state(self, state):
        for name in _EVOLVING:
            setattr(self, name, state[name])
        self.stale = False       # the restored outputs are those of the restored inputs
