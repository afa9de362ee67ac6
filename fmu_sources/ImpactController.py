"""ImpactController FMU: rack-pinion and slider-crank kinematics (Section 3.3).

Input: the base displacement z_base, or with ``external_base`` the base acceleration
a_base (held or first-order hold, integrated exactly from z_base_start, zdot_base_start).
Outputs: the piezo beam's longitudinal offset x and whether the tips overlap (``engaged``).
With z_base it is stateless, with direct feedthrough: the outputs follow the input as
soon as it is set (computed when they are next read or the state is saved,
``piezofmu.fmi.feedthrough``: a host that sets z_base before every doStep does not pay for
them twice); with a_base the outputs follow
the integrated base at each doStep.
"""
from piezofmu.fmi.derivatives import InterpolatingSlave
from piezofmu.fmi.feedthrough import OutputsOnRead
from piezofmu.fmi.slave_support import bool_param
from piezofmu.fmi.variables import IMPACT_CONTROLLER
from piezofmu.physics import ExternalBase, SliderCrank

_GEOMETRY = ("pinion_radius", "crank_radius", "rod_length", "crank_offset",
             "crank_angle_at_rest", "lever_gain", "engage_offset")


class ImpactController(OutputsOnRead, InterpolatingSlave):
    description = "Rack-pinion and in-line slider crank that gates the impacts"
    VARIABLES = IMPACT_CONTROLLER
    INTERPOLATED = ("a_base",)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.base = None        # ExternalBase with external_base, else None

    def make_model(self):
        v = self.core.values
        crank = SliderCrank(**{name: v[name] for name in _GEOMETRY})
        self.base = ExternalBase(v["z_base_start"], v["zdot_base_start"]) \
            if bool_param(v["external_base"]) else None
        return crank

    def advance(self, current_time, step_size):
        if self.base is not None:
            self.base.set_input(*self.take_input("a_base"))   # ValueError: fails the step
            self.base.step(step_size)
        self.publish()

    def inputs_changed(self):
        if self.base is None:           # with a_base the outputs change only at a doStep
            self.mark_stale()

    def _base_displacement(self) -> float:
        return self.base.z if self.base is not None else float(self.core.values["z_base"])

    def publish(self):
        crank, v = self.core.model, self.core.values
        x = crank.offset(self._base_displacement())
        v["x"], v["engaged"] = x, crank.overlaps(x)
        self.stale = False

    def slave_state(self):
        return self.base.get_state() if self.base is not None else {}

    def restore_slave_state(self, state):
        if self.base is not None:
            self.base.set_state(state)
        self.stale = False      # the restored outputs are those of the restored input

    # the fast path of a rollback: the integrated base's immutable snapshot (no dict)
    def slave_snapshot(self):
        return self.base.snapshot() if self.base is not None else None

    def restore_slave_snapshot(self, snapshot):
        if snapshot is not None:
            self.base.restore(snapshot)
        self.stale = False

    def reference_of(self, model, snapshot, values):
        # the snapshot's own form (this instance's base may have been rebuilt since)
        return ExternalBase.state_of(snapshot) if snapshot is not None else {}
