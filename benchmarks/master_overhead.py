"""Master overhead: wall time of the co-simulation over a bare loop of the same doSteps.

    python benchmarks/master_overhead.py

The bare loop instantiates the same three FMUs and calls doStep on the two beams at the
same communication points (and copies z_base to the controller), with no state saving,
event search or recording. Best of three runs each, in this one process.
"""
import time
from pathlib import Path

from piezofmu.run.config import load_config
from piezofmu.cosim.instance import FmuInstance
from piezofmu.run.wiring import fmu_parameters
from piezofmu.packaging.cache import ensure_fmus
from piezofmu.run.simulation import simulate

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "model1_bounce.toml"


def bare_loop(fmu_dir, config, steps: int, h: float) -> float:
    params = fmu_parameters(config)
    fmus = {k: FmuInstance(fmu_dir / f"{n}.fmu", k, params[k]) for k, n in
            (("driving", "DrivingBeam"), ("piezo", "PiezoBimorph"),
             ("controller", "ImpactController"))}
    start = time.perf_counter()
    for _ in range(steps):
        fmus["driving"].step(h)
        fmus["piezo"].step(h)
        fmus["controller"].set(z_base=fmus["driving"].get("z_base"))
    wall = time.perf_counter() - start
    for fmu in fmus.values():
        fmu.close()
    return wall


def main():
    fmu_dir = ensure_fmus()
    for h in (0.01, 5e-4):
        config = load_config(EXAMPLE, {"simulation.stop_time_s": 2.0,
                                       "simulation.output_interval_s": h,
                                       "simulation.max_step_s": h})
        master = min(simulate(config).summary["statistics"]["wall_time_s"] for _ in range(3))
        stats = simulate(config).summary["statistics"]
        bare = min(bare_loop(fmu_dir, config, stats["communication_steps"], h)
                   for _ in range(3))
        print(f"step {h * 1e3:g} ms: master {master:.3f} s ({stats['communication_steps']} "
              f"steps, {stats['rollbacks']} rollbacks, {stats['root_iterations']} root "
              f"iterations), bare doStep loop {bare:.3f} s, ratio {master / bare:.2f}")


if __name__ == "__main__":
    main()
