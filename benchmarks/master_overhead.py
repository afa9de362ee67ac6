"""Master overhead: wall time of the co-simulation over a bare loop of the same doSteps.

    python benchmarks/master_overhead.py [--repeat 5]

The bare loop instantiates the same FMUs the run uses (the two beams; bounce mode has no
controller) and calls doStep on them at the same communication points through the same
``FmuInstance``, with no state saving, event search, output reads or recording. Runs:
model I (examples/model1_bounce.toml, 2 s, 17 impacts) at 10 ms and 0.5 ms steps, and
issue 13's impact-rich run (benchmarks/impact_rich.toml, 86 impacts) at 1 ms. Each figure
is the best of ``--repeat`` runs in this one process (the machine is shared: the ratio of
two figures measured side by side is what counts).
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


def bare_loop(fmu_dir, config, steps: int, h: float) -> float:
    params = fmu_parameters(config)
    return timing.bare_loop(fmu_dir, [(name, key, params[key]) for key, name in
                                      (("driving", "DrivingBeam"), ("piezo", "PiezoBimorph"))],
                            steps, h)


def main(argv=None):
    args = timing.arguments(__doc__, argv, repeat=5)
    fmu_dir = ensure_fmus()
    ratios = []
    for path, h, label in RUNS:
        config = load_config(path, {"simulation.stop_time_s": 2.0,
                                    "simulation.output_interval_s": h,
                                    "simulation.max_step_s": h})
        stats = simulate(config, progress=False).summary["statistics"]
        master = min(simulate(config, progress=False).summary["statistics"]["wall_time_s"]
                     for _ in range(args.repeat))
        bare = min(bare_loop(fmu_dir, config, stats["communication_steps"], h)
                   for _ in range(args.repeat))
        predicting = dict(config, simulation=dict(config["simulation"], predict_events=True))
        predicted = min(simulate(predicting, progress=False).summary["statistics"]
                        ["wall_time_s"] for _ in range(args.repeat))
        ratios.append(master / bare)
        print(f"{label}, step {h * 1e3:g} ms: master {master:.3f} s "
              f"({stats['communication_steps']} steps, {sum(stats['events'].values())} events, "
              f"{stats['rollbacks']} rollbacks, {stats['root_iterations']} root iterations), "
              f"bare doStep loop {bare:.3f} s, ratio {master / bare:.2f} (with "
              f"simulation.predict_events: master {predicted:.3f} s, ratio "
              f"{predicted / bare:.2f})")
    return ratios


if __name__ == "__main__":
    main()
