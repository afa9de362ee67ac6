"""BaseExcitation FMU: a base motion (sine, chirp, record, random) for the harvester FMUs.

Outputs the base acceleration, velocity and displacement, mutually consistent (the
equations and the record's drift removal are in ``piezofmu.physics.excitation``), the
acceleration's time derivative through fmi2GetRealOutputDerivatives (so that a host can
pass a_base on as a first-order hold to the beams' input a_base), the instantaneous
frequency and the next time the acceleration's rate jumps. No inputs; the state is the time.
"""
from piezofmu.fmi.derivatives import InterpolatingSlave as Fmi2Slave  # see its docstring
from piezofmu.fmi.slave_support import SlaveCore
from piezofmu.fmi.variables import BASE_EXCITATION, OUTPUT_DERIVATIVES
from piezofmu.physics.excitation import motion_from

_NO_BREAKPOINT = 1e300
_DERIVATIVE_OF = OUTPUT_DERIVATIVES["BaseExcitation"]


class BaseExcitation(Fmi2Slave):
    description = "Base motion: sine, chirp, measured record or band-limited random"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.core = SlaveCore(self, BASE_EXCITATION)
        self.time = 0.0
        self.rate = 0.0          # da/dt (m/s^3) now

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.time = float(start_time)

    def exit_initialization_mode(self):
        self.core.build(self._motion)
        self._publish()

    def _motion(self):
        v = self.core.values
        seed = float(v["seed"])
        if not (seed >= 0.0 and seed == int(seed) and seed < 2.0**53):
            raise ValueError(f"seed must be a whole number in [0, 2^53), got {seed!r}")
        return motion_from(v["kind"], amplitude=v["amplitude"], frequency=v["frequency"],
                           start_hz=v["start_hz"], stop_hz=v["stop_hz"],
                           duration=v["duration"], sweep=v["sweep"], constant=v["constant"],
                           acceleration=v["acceleration"], record_file=v["record_file"],
                           time_column=v["time_column"],
                           acceleration_column=v["acceleration_column"], scale=v["scale"],
                           psd=v["psd"], band_lo=v["band_lo"], band_hi=v["band_hi"],
                           seed=int(seed))

    def do_step(self, current_time, step_size):
        if not self.core.can_step(step_size):
            return False
        self.time = float(current_time) + float(step_size)
        return self._publish()

    def _publish(self) -> bool:
        motion, v = self.core.model, self.core.values
        if motion is None:
            return False
        try:
            z, zdot, a, self.rate = motion.at(self.time)
        except ValueError as error:
            self.core.fail(f"{self.instance_name}: {error}")
            return False
        breakpoint_ = motion.next_breakpoint(self.time)
        frequency = motion.frequency(self.time) if hasattr(motion, "frequency") else 0.0
        v.update(a_base=a, zdot_base=zdot, z_base=z, frequency_now=frequency,
                 next_breakpoint=min(breakpoint_, _NO_BREAKPOINT))
        return True

    def output_derivative(self, name, order):
        if order != 1 or name not in _DERIVATIVE_OF:
            return None
        source = _DERIVATIVE_OF[name]
        return self.rate if source is None else self.core.values[source]

    def _get_fmu_state(self):
        return self.core.get_state({"time": self.time, "rate": self.rate})

    def _set_fmu_state(self, state):
        physics = self.core.set_state(state)
        self.time, self.rate = physics["time"], physics["rate"]
