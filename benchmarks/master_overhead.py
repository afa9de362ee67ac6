"""Master overhead: wall time of the co-simulation over bare loops of doStep calls.

    python benchmarks/master_overhead.py [--repeat 5]

Two bare loops, each on the same FMUs the run uses (the two beams; bounce mode has no
controller), through the same ``FmuInstance``, with no state saving or restoring, event
search, output reads or recording:

* "communication steps": one doStep per FMU at each communication point of the run (its
  number of steps of the nominal length): what the run would cost if no step were ever
  rolled back or searched;
* "every doStep": every doStep the master made, rollbacks, event location and trial steps
  included, replayed in the same order with the same lengths and times (recorded in an
  untimed run): the issue's "bare loop of the same doStep calls", so its ratio is the
  master's own cost (state saving and restoring, reads, recording, decisions) alone.

Each line prints both ratios: first to the communication steps' loop, then to every
doStep's. Runs: model I (examples/model1_bounce.toml, 2 s, 17 impacts) at 10 ms and 0.5 ms
steps, and issue 13's impact-rich run (benchmarks/impact_rich.toml, 86 impacts) at 1 ms;
each also with ``simulation.predict_events`` (against its own loops). Each figure is the
best of ``--repeat`` rounds in this one process, the master and both loops alternating in
each (the machine is shared: the ratio of two figures measured side by side is what counts).

Last line: the master's own Python per clear step, per output row and per on_step, with
the FMUs replaced by ``FreeTips`` (two tips in free sinusoidal flight far apart, in plain
Python, whose own step and read cost is measured alongside and subtracted; best of 15 or
3x ``--repeat`` rounds, the variants alternating): 2000 steps of 1 ms, all clear, one row
each; the row with the recorder, RunStore, phases and windows of ``simulate``, on_step
with its FiniteWatch and stop check (no progress bar).
"""
import math
import time
from pathlib import Path
from types import SimpleNamespace

import timing
from piezofmu.cosim.master import Master, Settings
from piezofmu.cosim.record import Recorder
from piezofmu.packaging.cache import ensure_fmus
from piezofmu.run import guards, signals
from piezofmu.run.config import load_config
from piezofmu.run.phases import PhaseTracker
from piezofmu.run.simulation import WATCHED, _columns, after_each_step, simulate
from piezofmu.run.store import RunStore, WindowStatistics
from piezofmu.run.wiring import fmu_parameters

HERE = Path(__file__).resolve().parent
MODEL1 = HERE.parent / "examples" / "model1_bounce.toml"
IMPACT_RICH = HERE / "impact_rich.toml"
RUNS = ((MODEL1, 0.01, "model I"), (MODEL1, 5e-4, "model I"),
        (IMPACT_RICH, 1e-3, "impact-rich"))


BEAMS = (("driving", "DrivingBeam"), ("piezo", "PiezoBimorph"))


def beams(config) -> list:
    params = fmu_parameters(config)
    return [(name, key, params[key]) for key, name in BEAMS]


def measured(fmu_dir, config, repeat: int, h: float):
    """Best wall times (s) of the master (its run alone), the communication steps' bare loop
    and the every-doStep replay, the three alternating in each of ``repeat`` rounds (the
    load of a shared machine weighs on all alike); doSteps per FMU; the run's statistics."""
    calls, result = timing.recorded_steps(lambda: simulate(config, progress=False))
    stats = result.summary["statistics"]
    fns = (lambda: simulate(config, progress=False).summary["statistics"]["wall_time_s"],
           lambda: timing.bare_loop(fmu_dir, beams(config), stats["communication_steps"], h),
           lambda: timing.replay(fmu_dir, beams(config), calls))
    best = [float("inf")] * len(fns)
    for _ in range(repeat):
        best = [min(b, fn()) for b, fn in zip(best, fns)]
    return (*best, sum(1 for name, _, _ in calls if name == "driving"), stats)


class FreeTips:
    """Stands in for an FmuInstance: a tip in free flight z = a sin(w t), outputs in one
    list (the batched read), stepped and restored at no FMU cost."""

    NAMES = ("z", "zdot", "m_eff", "voltage", "power", "energy", "energy_stored")

    def __init__(self, amplitude: float, frequency_hz: float):
        self.a, self.w, self.time, self._values = amplitude, 2 * math.pi * frequency_hz, 0.0, None
        self.variables = {n: SimpleNamespace(type="Real", unit=None) for n in self.NAMES}
        self._slot = {n: i for i, n in enumerate(self.NAMES)}

    def slots(self, *names):
        return tuple(self._slot[n] for n in names)

    few = slots

    def read(self):
        if self._values is None:
            s, c = math.sin(self.w * self.time), math.cos(self.w * self.time)
            self._values = [self.a * s, self.a * self.w * c, 1e-3, s, s * s, self.time, 1.0]
        return self._values

    read_few = read

    def get(self, *names):
        values = [self.read()[self._slot[n]] for n in names]
        return values[0] if len(names) == 1 else values

    def step(self, h):
        self._values = None
        self.time += h

    def set(self, **values):
        self._values = None

    def get_state(self):
        return None, self.time

    def set_state(self, state):
        self._values, self.time = None, state[1]

    def free_state(self, state):
        pass


def own_python(repeat: int):
    """(us per clear step, per output row, per on_step) of the master's own Python."""
    steps, h = 2000, 1e-3

    class NoRows:
        def row(self, master, event):
            pass

    def wall(rows: bool, after_step: bool) -> float:
        lower, upper = FreeTips(1e-3, 14.0), FreeTips(1e-4, 90.0)
        tips = {"driving": lower, "piezo": upper}
        probes = {f"{key}.{name}": (tips[key], name) for key, name in
                  (("driving", "z"), ("driving", "zdot"), ("piezo", "z"), ("piezo", "zdot"),
                   ("piezo", "voltage"), ("piezo", "power"), ("piezo", "energy"))}
        recorder = NoRows() if not rows else Recorder(None, probes, sink=RunStore(
            None, _columns(probes), True, [PhaseTracker(0.01), WindowStatistics(1.0 / 14)]))
        master = Master(lower, upper, Settings(mode="bounce", restitution=0.8, rest_gap=0.01,
                                               max_step=h, output_interval=h), recorder)
        with signals.stop_signals() as stop:
            on_step = after_each_step(guards.FiniteWatch(
                {key: (tips[key], WATCHED[key]) for key in WATCHED}), stop) \
                if after_step else None
            start = time.perf_counter()
            master.run(steps * h, on_step=on_step)
            wall = time.perf_counter() - start
        assert master.stats.clear_steps == master.stats.communication_steps == steps
        return wall

    def tips_alone() -> float:
        lower, upper = FreeTips(1e-3, 14.0), FreeTips(1e-4, 90.0)
        start = time.perf_counter()
        for _ in range(steps):
            lower.step(h)
            upper.step(h)
            lower.read()
            upper.read()
        return time.perf_counter() - start

    fns = (tips_alone, lambda: wall(False, False), lambda: wall(True, False),
           lambda: wall(True, True))
    best = [float("inf")] * len(fns)
    for _ in range(repeat):         # the four alternating: the load weighs on all alike
        best = [min(b, fn()) for b, fn in zip(best, fns)]
    return tuple(1e6 * (b - a) / steps for a, b in zip(best, best[1:]))


def main(argv=None):
    args = timing.arguments(__doc__, argv, repeat=5)
    fmu_dir = ensure_fmus()
    ratios = []
    for path, h, label in RUNS:
        config = load_config(path, {"simulation.stop_time_s": 2.0,
                                    "simulation.output_interval_s": h,
                                    "simulation.max_step_s": h})
        master, bare, every, steps, stats = measured(fmu_dir, config, args.repeat, h)
        predicting = dict(config, simulation=dict(config["simulation"], predict_events=True))
        p_master, p_bare, p_every, p_steps, _ = measured(fmu_dir, predicting, args.repeat, h)
        ratios.append((master / bare, master / every))
        print(f"{label}, step {h * 1e3:g} ms: master {master:.3f} s "
              f"({stats['communication_steps']} steps, {sum(stats['events'].values())} events, "
              f"{stats['rollbacks']} rollbacks, {stats['root_iterations']} root iterations); "
              f"ratio {master / bare:.2f} to the communication steps' bare loop "
              f"({bare:.3f} s), {master / every:.2f} to every doStep's ({steps} per FMU, "
              f"{every:.3f} s) (with simulation.predict_events: master {p_master:.3f} s, "
              f"ratios {p_master / p_bare:.2f} and {p_master / p_every:.2f}, {p_steps} doSteps "
              f"per FMU)")
    clear, row, after = own_python(max(3 * args.repeat, 15))
    print(f"the master's own Python (free-flying tips in Python instead of FMUs, their cost "
          f"subtracted): {clear:.2f} us per clear step, {row:.2f} us per output row, "
          f"{after:.2f} us per on_step (FiniteWatch and stop check)")
    return ratios


if __name__ == "__main__":
    main()
