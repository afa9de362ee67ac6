"""Model I over 2 s: wall time, impacts per second, and the ratio against solve_ivp.

    python benchmarks/model1_speed.py

The co-simulation locates impacts to 1e-12 s with exact steps; its communication step
(10 ms here, and 0.5 ms as in the example, for plots) does not change the impact times.
solve_ivp (DOP853, rtol 1e-12, the tightest it takes) with a terminal event is the
baseline; the largest difference of the two sets of impact times is printed. Each wall time
is the best of three rounds in this one process, the three runs alternating in each.
"""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from solve_ivp_reference import impact_times, lumped_parameters  # noqa: E402

import timing  # noqa: E402

from piezofmu.run.config import load_config  # noqa: E402
from piezofmu.packaging.cache import ensure_fmus
from piezofmu.run.simulation import simulate  # noqa: E402

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "model1_bounce.toml"


def main():
    ensure_fmus()
    config = load_config(EXAMPLE, {"simulation.stop_time_s": 2.0,
                                   "simulation.output_interval_s": 0.01,
                                   "simulation.max_step_s": 0.01})
    fine = load_config(EXAMPLE, {"simulation.stop_time_s": 2.0})
    params = lumped_parameters(config)
    simulate(config)                                       # warm: FMUs extracted, imported
    (cosim_wall, fine_wall, ivp_wall), (result, fine_result, reference) = \
        timing.best_of_interleaved(3, lambda: simulate(config), lambda: simulate(fine),
                                   lambda: impact_times(params, 2.0))

    reference = [t for t, _, _ in reference]
    ours = [i["t"] for i in result.impacts]
    fine_times = [i["t"] for i in fine_result.impacts]
    n = min(len(ours), len(reference))
    diff = np.max(np.abs(np.array(ours[:n]) - np.array(reference[:n]))) if n else float("nan")
    step_diff = np.max(np.abs(np.array(ours) - np.array(fine_times)))
    print(f"co-simulation, 10 ms steps : {cosim_wall:.3f} s wall for 2 s simulated, "
          f"{len(ours)} impacts ({len(ours) / 2.0:.1f} impacts per simulated second)")
    print(f"co-simulation, 0.5 ms steps: {fine_wall:.3f} s wall, {len(fine_times)} impacts; "
          f"impact times differ from the 10 ms run by at most {step_diff:.1e} s")
    print(f"solve_ivp DOP853 rtol 1e-12: {ivp_wall:.3f} s wall, {len(reference)} impacts")
    print(f"largest impact-time difference, co-simulation vs solve_ivp: {diff:.1e} s")
    print(f"speed ratio solve_ivp / co-simulation: {ivp_wall / cosim_wall:.1f} (10 ms steps), "
          f"{ivp_wall / fine_wall:.1f} (0.5 ms steps)")


if __name__ == "__main__":
    main()
