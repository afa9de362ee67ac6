"""Issue 13's impact-rich run of model I: co-simulation vs solve_ivp, and impact accuracy.

    python benchmarks/impact_rich_speed.py [--interval 1e-3] [--repeat 5]

The run (benchmarks/impact_rich.toml): f = 14 Hz, Q = 4 mm, a 2 g / 12 N/m driving beam on
a 1 g / 400 N/m bimorph (theta 1e-4 N/V, Cp 20 nF, R 50 kOhm), gap 2 mm, e = 0.8, 2 s,
86 impacts. Baseline: scipy solve_ivp (DOP853, rtol 1e-12, atol 1e-14) with a
terminal gap event and a restitution restart at each impact, output on the same grid
(t_eval), written from docs/design.md's equations (tests/solve_ivp_reference.py). Exact
reference for the impact times: ``analysis.trajectory.EventSimulation`` (matrix
exponentials of the coupled flow, the gap's zeros found on that analytic function); the
same reference from a driving tip started 1e-15 m off shows how fast a rounding-level
difference grows from impact to impact on this run. Each
wall time is the best of ``--repeat`` rounds in this one process, the runs alternating; the
ratio compares the two measured here. The co-simulation runs as configured (event search with
rollbacks) and with ``simulation.predict_events`` (steps chosen from the beams' output
derivatives near a contact). "Setup and finish" is the best over the rounds of simulate()'s
wall time beyond its master's run (FMU instantiation, models, the store, the summary).
"""
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
from solve_ivp_reference import impact_times, lumped_parameters  # noqa: E402

import timing  # noqa: E402

from piezofmu.analysis.system import CoupledSystem  # noqa: E402
from piezofmu.analysis.trajectory import EventSimulation  # noqa: E402
from piezofmu.packaging.cache import ensure_fmus  # noqa: E402
from piezofmu.run.config import load_config  # noqa: E402
from piezofmu.run.simulation import simulate  # noqa: E402

CONFIG = HERE / "impact_rich.toml"


def main(argv=None):
    args = timing.arguments(__doc__, argv, interval=1e-3, repeat=5)
    ensure_fmus()
    config = load_config(CONFIG, {"simulation.output_interval_s": args.interval,
                                  "simulation.max_step_s": args.interval})
    stop = config["simulation"]["stop_time_s"]
    predicting = dict(config, simulation=dict(config["simulation"], predict_events=True))
    simulate(config, progress=False)                        # warm: FMUs extracted, imported
    grid = np.arange(0.0, stop + 0.5 * args.interval, args.interval)
    params = lumped_parameters(config)
    outside = []        # s: simulate()'s setup and finish, its wall time beyond master.run

    def cosim():
        start = time.perf_counter()
        result = simulate(config, progress=False)
        outside.append(time.perf_counter() - start
                       - result.summary["statistics"]["wall_time_s"])
        return result
    (cosim_wall, ivp_wall, predicted_wall), (result, ivp, predicted) = \
        timing.best_of_interleaved(args.repeat, cosim,
                                   lambda: impact_times(params, stop, atol=1e-14, t_eval=grid),
                                   lambda: simulate(predicting, progress=False))
    system = CoupledSystem(config)
    exact = EventSimulation(system).run(system.from_tips(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                                        0.0, stop)
    ours = result.impacts["t"]
    ref = np.array([i["t"] for i in exact.impacts])
    ivp_t = np.array([t for t, _, _ in ivp])
    n = 10
    stats = result.summary["statistics"]
    print(f"co-simulation, {args.interval * 1e3:g} ms output: {cosim_wall:.3f} s wall, "
          f"{len(result.time)} rows, {len(ours)} impacts, {stats['communication_steps']} "
          f"steps, "
          f"{stats['rollbacks']} rollbacks, {stats['root_iterations']} root iterations; "
          f"setup and finish (outside the master's run) {1e3 * min(outside):.1f} ms")
    print(f"solve_ivp DOP853 rtol 1e-12 atol 1e-14 (t_eval on the same grid): "
          f"{ivp_wall:.3f} s wall, {len(ivp_t)} impacts")
    print(f"speed ratio solve_ivp / co-simulation: {ivp_wall / cosim_wall:.1f}x")
    p_stats, p_t = predicted.summary["statistics"], predicted.impacts["t"]
    print(f"with simulation.predict_events = true: {predicted_wall:.3f} s wall "
          f"({ivp_wall / predicted_wall:.1f}x solve_ivp), {p_stats['predicted_steps']} of "
          f"{p_stats['communication_steps']} steps predicted from output derivatives, "
          f"{p_stats['rollbacks']} rollbacks; its first 10 impact times within "
          f"{np.max(np.abs(p_t[:10] - ref[:10])):.1e} s of the exact reference")
    print(f"first {n} impact times, co-simulation vs exact event-driven reference: largest "
          f"difference {np.max(np.abs(ours[:n] - ref[:n])):.1e} s "
          f"(solve_ivp: {np.max(np.abs(ivp_t[:n] - ref[:n])):.1e} s)")
    # the run's sensitivity: the exact reference from a driving tip started 1e-15 m off
    nudged = np.array([i["t"] for i in EventSimulation(system).run(
        system.from_tips(1e-15, 0.0, 0.0, 0.0, 0.0, 0.0), 0.0, stop).impacts])
    common = min(len(ours), len(ref), len(nudged))
    print(f"all {common} impacts vs the exact reference ({len(ref)} impacts): largest "
          f"difference {np.max(np.abs(ours[:common] - ref[:common])):.1e} s; the exact "
          f"reference itself, its driving tip started 1e-15 m off, moves by "
          f"{np.max(np.abs(nudged[:common] - ref[:common])):.1e} s (errors grow from impact "
          f"to impact)")
    return ivp_wall / cosim_wall


if __name__ == "__main__":
    main()
