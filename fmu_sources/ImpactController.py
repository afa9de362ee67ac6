"""ImpactController FMU: rack-pinion and slider-crank kinematics (Section 3.3).

Input: the base displacement. Outputs: the piezo beam's longitudinal offset x and whether
the tips overlap (``engaged``). Stateless, with direct feedthrough: the outputs follow
the input as soon as it is set.
"""
from pythonfmu import Fmi2Slave

from piezofmu.fmi.slave_support import SlaveCore
from piezofmu.fmi.variables import IMPACT_CONTROLLER
from piezofmu.physics import SliderCrank

_GEOMETRY = ("pinion_radius", "crank_radius", "rod_length", "crank_offset",
             "crank_angle_at_rest", "lever_gain", "engage_offset")


class ImpactController(Fmi2Slave):
    description = "Rack-pinion and in-line slider crank that gates the impacts"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.core = SlaveCore(self, IMPACT_CONTROLLER, on_set=self._publish)

    def exit_initialization_mode(self):
        v = self.core.values
        self.core.build(lambda: SliderCrank(**{name: v[name] for name in _GEOMETRY}))
        self._publish()

    def do_step(self, current_time, step_size):
        if self.core.failed or self.core.model is None:
            return False
        self._publish()
        return True

    def _publish(self):
        crank, v = self.core.model, self.core.values
        if crank is not None:
            v["x"] = crank.offset(float(v["z_base"]))
            v["engaged"] = crank.engaged(float(v["z_base"]))

    def _get_fmu_state(self):
        return self.core.get_state()

    def _set_fmu_state(self, state):
        self.core.set_state(state)
