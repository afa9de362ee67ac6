"""Sweep throughput: points per second on 1 and 2 local worker processes and on a Dask
LocalCluster with 2 workers, and where the time goes.

    python benchmarks/sweep_throughput.py [--points 16] [--stop 2.0] [--repeat 2]

A 1-D sweep of model I (examples/model1_bounce.toml, ``--stop`` s per point) over the
excitation frequency from 6 to 10 Hz, ``run_sweep`` as ``piezofmu sweep`` runs it. Local
workers are fresh processes started by the sweep (forked or spawned,
``runners.worker_start_method``; their start-up is part of the figure, as for a user); the Dask cluster (2 worker processes, 1 thread each) is started
before the timing, as a long-lived cluster would be. The machine has 2 cores, shared: the
ratio 2 workers / 1 worker is measured in this one run, and bounded by what else runs. The
three sweeps run ``--repeat`` times in turn; each line is the best (fastest) of its sweep.

Per sweep, from the workers' own clocks (``run_sweep(timings=...)``): the start-up (from
the call until the first point starts on a worker: the workers' start, imports and, for
local workers, the FMUs' loading by a run of one output interval, ``runners._warm_up``),
the mean wall time of a point (the first point of each worker, which a Dask worker starts
by loading the FMUs, apart), and the end (from the last point's end until run_sweep returns: the workers' exit and the
results file written). The last line: what 2 workers could give at best with the 1-worker
sweep's serial part (start-up, the first point's extra time, end) and point time.
"""
import logging
import tempfile
import time
from pathlib import Path

import timing
from piezofmu.packaging.cache import ensure_fmus
from piezofmu.studies.sweep import axis_values, run_sweep
from piezofmu.studies.sweep.runners import worker_start_method

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "model1_bounce.toml"


def timed_sweep(points: int, stop: float, **where) -> dict:
    """The sweep's wall time (s) and its parts."""
    import statistics     # here: 'spawn' workers import this script again (decimal: ~20 ms)
    axes = [("excitation.frequency_hz", axis_values(6.0, 10.0, points))]
    timings = []
    method = "Dask" if "scheduler" in where else worker_start_method()
    with tempfile.TemporaryDirectory() as tmp:
        start = time.time()
        rows = run_sweep(EXAMPLE, axes, Path(tmp) / "sweep.csv", progress=False,
                         overrides={"simulation.stop_time_s": stop}, timings=timings, **where)
        end = time.time()
    failed = [row for row in rows if row["error"]]
    if failed:
        raise SystemExit(f"point {failed[0]['index']} failed: {failed[0]['error']}")
    by_worker = {}
    for point in sorted(timings, key=lambda p: p["start"]):
        by_worker.setdefault(point["pid"], []).append(point["end"] - point["start"])
    return {"wall": end - start, "workers": len(by_worker), "method": method,
            "startup": min(p["start"] for p in timings) - start,
            "end": end - max(p["end"] for p in timings),
            "first": statistics.mean(walls[0] for walls in by_worker.values()),
            "point": statistics.mean(w for walls in by_worker.values() for w in walls[1:])}


def dask_sweep(points: int, stop: float) -> dict:
    """On a LocalCluster started (its workers up) before the timing, and closed after."""
    from distributed import Client, LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=logging.CRITICAL) as cluster, \
            Client(cluster) as client:
        client.run(lambda: None)
        return timed_sweep(points, stop, scheduler=client)


def main(argv=None):
    args = timing.arguments(__doc__, argv, points=16, stop=2.0, repeat=2)
    ensure_fmus()
    best = {}
    # the local rounds first: a LocalCluster leaves threads in this process, after which
    # local workers are spawned, not forked (runners.worker_start_method)
    rounds = [lambda: {"1 local worker": timed_sweep(args.points, args.stop, workers=1),
                       "2 local workers": timed_sweep(args.points, args.stop, workers=2)},
              lambda: {"Dask LocalCluster, 2 workers": dask_sweep(args.points, args.stop)}]
    for measure in rounds:
        for _ in range(args.repeat):
            for label, run in measure().items():
                if label not in best or run["wall"] < best[label]["wall"]:
                    best[label] = run
    rates = {label: args.points / run["wall"] for label, run in best.items()}
    for label, run in best.items():
        print(f"sweep of {args.points} points ({args.stop:g} s each), {label}: "
              f"{rates[label]:.2f} points/s ({run['wall']:.2f} s: start-up "
              f"{run['startup']:.2f} s, a point {run['point']:.3f} s, the first of each of "
              f"the {run['workers']} workers {run['first']:.3f} s, end {run['end']:.2f} s; "
              f"workers by {run['method']})")
    print(f"2 local workers / 1: {rates['2 local workers'] / rates['1 local worker']:.2f}x; "
          f"Dask 2 workers / 1 local: "
          f"{rates['Dask LocalCluster, 2 workers'] / rates['1 local worker']:.2f}x")
    one = best["1 local worker"]
    serial = one["startup"] + one["first"] - one["point"] + one["end"]
    work = args.points * one["point"]
    print(f"the serial part of the 1-worker sweep: {serial:.2f} s (start-up, the first point's "
          f"extra {one['first'] - one['point']:.2f} s, end); with it and {args.points} points "
          f"of {one['point']:.3f} s, 2 perfectly parallel workers would give "
          f"{(serial + work) / (serial + work / 2):.2f}x")
    return rates


if __name__ == "__main__":
    main()
