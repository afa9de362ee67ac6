"""BaseExcitation FMU: a base motion (sine, chirp, record, random) for the harvester FMUs.

Outputs the base acceleration, velocity and displacement, mutually consistent (the
equations and the record's drift removal are in ``piezofmu.physics.excitation``), the
acceleration's time derivative through fmi2GetRealOutputDerivatives (so that a host can
pass a_base on as a first-order hold to the beams' input a_base), the instantaneous
frequency and the next time the acceleration's rate jumps. No inputs; the state is the time.
"""
from piezofmu.fmi.derivatives import InterpolatingSlave
from piezofmu.fmi.variables import BASE_EXCITATION, OUTPUT_DERIVATIVES
from piezofmu.physics.excitation import motion_from

_NO_BREAKPOINT = 1e300
_DERIVATIVE_OF = OUTPUT_DERIVATIVES["BaseExcitation"]


class BaseExcitation(InterpolatingSlave):
    description = "Base motion: sine, chirp, measured record or band-limited random"
    VARIABLES = BASE_EXCITATION

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.rate = 0.0          # da/dt (m/s^3) now

    def make_model(self):
        v = self.core.values
        self.time = self.start_time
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

    def advance(self, current_time, step_size):
        self.time = current_time + step_size
        self.publish()

    def publish(self):
        motion, v = self.core.model, self.core.values
        z, zdot, a, self.rate = motion.at(self.time)   # ValueError: the FMU fails
        breakpoint_ = motion.next_breakpoint(self.time)
        frequency = motion.frequency(self.time) if hasattr(motion, "frequency") else 0.0
        v.update(a_base=a, zdot_base=zdot, z_base=z, frequency_now=frequency,
                 next_breakpoint=min(breakpoint_, _NO_BREAKPOINT))

    def output_derivative(self, name, order):
        if order != 1 or name not in _DERIVATIVE_OF:
            return None
        source = _DERIVATIVE_OF[name]
        return self.rate if source is None else self.core.values[source]

    def slave_state(self):
        return {"time": self.time, "rate": self.rate}

    def restore_slave_state(self, state):
        self.time, self.rate = state["time"], state["rate"]
