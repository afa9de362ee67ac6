"""ImpactController FMU: rack-pinion and slider-crank kinematics (Section 3.3).

Input: the base displacement. Outputs: the piezo beam's longitudinal offset x and whether
the tips overlap (``engaged``). Stateless, with direct feedthrough: the outputs follow
the input as soon as it is set.
"""
from piezofmu.fmi.slave_support import FmiSlave as Fmi2Slave  # pythonfmu's loader looks
from piezofmu.fmi.variables import IMPACT_CONTROLLER          # for "class X(Fmi2Slave)"
from piezofmu.physics import SliderCrank

_GEOMETRY = ("pinion_radius", "crank_radius", "rod_length", "crank_offset",
             "crank_angle_at_rest", "lever_gain", "engage_offset")


class ImpactController(Fmi2Slave):
    description = "Rack-pinion and in-line slider crank that gates the impacts"
    VARIABLES = IMPACT_CONTROLLER

    # pythonfmu 0.7's library crashes on the second instantiation of a slave whose
    # __init__ is inherited from another module (seen here); defining it here avoids that.
    def __init__(self, **kwargs):
        super().__init__(**kwargs)

    def make_model(self):
        v = self.core.values
        return SliderCrank(**{name: v[name] for name in _GEOMETRY})

    def advance(self, current_time, step_size):
        self.publish()

    def inputs_changed(self):
        if self.core.model is not None:
            self.publish()

    def publish(self):
        crank, v = self.core.model, self.core.values
        v["x"] = crank.offset(float(v["z_base"]))
        v["engaged"] = crank.engaged(float(v["z_base"]))
