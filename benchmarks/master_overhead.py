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

Runs: model I (examples/model1_bounce.toml, 2 s, 17 impacts) at 10 ms and 0.5 ms steps,
and issue 13's impact-rich run (benchmarks/impact_rich.toml, 86 impacts) at 1 ms. Each
figure is the best of ``--repeat`` runs in this one process (the machine is shared: the
ratio of two figures measured side by side is what counts).
"""
from pathlib import Path

import timing
from piezofmu.packaging.cache import ensure_fmus
from piezofmu.run.config import load_config
from piezofmu.run.simulation import simulate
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


def measured(fmu_dir, config, repeat: int):
    """(master's wall time, every-doStep replay's wall time, doSteps per FMU, statistics)."""
    stats = simulate(config, progress=False).summary["statistics"]
    calls = timing.recorded_steps(lambda: simulate(config, progress=False))
    master = min(simulate(config, progress=False).summary["statistics"]["wall_time_s"]
                 for _ in range(repeat))
    every = min(timing.replay(fmu_dir, beams(config), calls) for _ in range(repeat))
    return master, every, sum(1 for name, _, _ in calls if name == "driving"), stats


def main(argv=None):
    args = timing.arguments(__doc__, argv, repeat=5)
    fmu_dir = ensure_fmus()
    ratios = []
    for path, h, label in RUNS:
        config = load_config(path, {"simulation.stop_time_s": 2.0,
                                    "simulation.output_interval_s": h,
                                    "simulation.max_step_s": h})
        master, every, steps, stats = measured(fmu_dir, config, args.repeat)
        bare = min(timing.bare_loop(fmu_dir, beams(config), stats["communication_steps"], h)
                   for _ in range(args.repeat))
        predicting = dict(config, simulation=dict(config["simulation"], predict_events=True))
        p_master, p_every, p_steps, _ = measured(fmu_dir, predicting, args.repeat)
        ratios.append((master / bare, master / every))
        print(f"{label}, step {h * 1e3:g} ms: master {master:.3f} s "
              f"({stats['communication_steps']} steps, {sum(stats['events'].values())} events, "
              f"{stats['rollbacks']} rollbacks, {stats['root_iterations']} root iterations); "
              f"ratio {master / bare:.2f} to the communication steps' bare loop "
              f"({bare:.3f} s), {master / every:.2f} to every doStep's ({steps} per FMU, "
              f"{every:.3f} s) (with simulation.predict_events: master {p_master:.3f} s, "
              f"ratios {p_master / bare:.2f} and {p_master / p_every:.2f}, {p_steps} doSteps "
              f"per FMU)")
    return ratios


if __name__ == "__main__":
    main()
