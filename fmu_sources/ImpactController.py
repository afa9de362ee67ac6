"""ImpactController FMU: rack-pinion and slider-crank kinematics (Section 3.3).

Input: the base displacement z_base, or with ``external_base`` the base acceleration
a_base (held or first-order hold, integrated exactly from z_base_start, zdot_base_start).
Outputs: the piezo beam's longitudinal offset x and whether the tips overlap (``engaged``).
With z_base it is stateless, with direct feedthrough: the outputs follow the input as
soon as it is set; with a_base the outputs follow the integrated base at each doStep.
"""
from piezofmu.fmi.derivatives import InterpolatingSlave as Fmi2Slave  # see its docstring
from piezofmu.fmi.derivatives import derivative_key
from piezofmu.fmi.slave_support import SlaveCore, bool_param
from piezofmu.fmi.variables import IMPACT_CONTROLLER
from piezofmu.physics import ExternalBase, SliderCrank

_GEOMETRY = ("pinion_radius", "crank_radius", "rod_length", "crank_offset",
             "crank_angle_at_rest", "lever_gain", "engage_offset")


class ImpactController(Fmi2Slave):
    description = "Rack-pinion and in-line slider crank that gates the impacts"
    INTERPOLATED = ("a_base",)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.core = SlaveCore(self, IMPACT_CONTROLLER, on_set=self._publish)
        self.declare_input_derivatives()
        self.base = None        # ExternalBase with external_base, else None

    def exit_initialization_mode(self):
        v = self.core.values
        self.core.build(lambda: SliderCrank(**{name: v[name] for name in _GEOMETRY}))
        if bool_param(v["external_base"]):
            try:
                self.base = ExternalBase(v["z_base_start"], v["zdot_base_start"])
            except ValueError as error:
                self.core.fail(f"{self.instance_name}: invalid parameter: {error}")
        self._publish()

    def do_step(self, current_time, step_size):
        if self.core.failed or self.core.model is None:
            return False
        if self.base is not None:
            v = self.core.values
            key = derivative_key("a_base")
            slope, v[key] = float(v[key]), 0.0
            try:
                self.base.set_input(float(v["a_base"]), slope)
            except ValueError as error:
                self.core.fail(f"{self.instance_name}: {error}")
                return False
            self.base.step(float(step_size))
        self._publish()
        return True

    def _base_displacement(self) -> float:
        return self.base.z if self.base is not None else float(self.core.values["z_base"])

    def _publish(self):
        crank, v = self.core.model, self.core.values
        if crank is not None:
            zb = self._base_displacement()
            v["x"] = crank.offset(zb)
            v["engaged"] = crank.engaged(zb)

    def _get_fmu_state(self):
        return self.core.get_state(self.base.get_state() if self.base is not None else None)

    def _set_fmu_state(self, state):
        physics = self.core.set_state(state)
        if physics is not None and self.base is not None:
            self.base.set_state(physics)
