"""Sweep throughput: points per second on 1 and 2 local worker processes and on a Dask
LocalCluster with 2 workers.

    python benchmarks/sweep_throughput.py [--points 16] [--stop 2.0]

A 1-D sweep of model I (examples/model1_bounce.toml, ``--stop`` s per point) over the
excitation frequency from 6 to 10 Hz, ``run_sweep`` as ``piezofmu sweep`` runs it. Local
workers are fresh 'spawn' processes started by the sweep (their start-up is part of the
figure, as for a user); the Dask cluster (2 worker processes, 1 thread each) is started
before the timing, as a long-lived cluster would be. The machine has 2 cores, shared: the
ratio 2 workers / 1 worker is measured in this one run, and bounded by what else runs.
"""
import logging
import tempfile
import time
from pathlib import Path

import timing
from piezofmu.packaging.cache import ensure_fmus
from piezofmu.studies.sweep import axis_values, run_sweep

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "model1_bounce.toml"


def timed_sweep(points: int, stop: float, **where) -> float:
    axes = [("excitation.frequency_hz", axis_values(6.0, 10.0, points))]
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        rows = run_sweep(EXAMPLE, axes, Path(tmp) / "sweep.csv", progress=False,
                         overrides={"simulation.stop_time_s": stop}, **where)
        wall = time.perf_counter() - start
    failed = [row for row in rows if row["error"]]
    if failed:
        raise SystemExit(f"point {failed[0]['index']} failed: {failed[0]['error']}")
    return wall


def main(argv=None):
    args = timing.arguments(__doc__, argv, points=16, stop=2.0)
    ensure_fmus()
    rates = {}
    for workers in (1, 2):
        wall = timed_sweep(args.points, args.stop, workers=workers)
        rates[f"{workers} local worker{'s' if workers > 1 else ''}"] = args.points / wall
    from distributed import Client, LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=logging.CRITICAL) as cluster, \
            Client(cluster) as client:
        client.run(lambda: None)                        # workers up before the timing
        wall = timed_sweep(args.points, args.stop, scheduler=client)
        rates["Dask LocalCluster, 2 workers"] = args.points / wall
    for label, rate in rates.items():
        print(f"sweep of {args.points} points ({args.stop:g} s each), {label}: "
              f"{rate:.2f} points/s")
    print(f"2 local workers / 1: {rates['2 local workers'] / rates['1 local worker']:.2f}x; "
          f"Dask 2 workers / 1 local: "
          f"{rates['Dask LocalCluster, 2 workers'] / rates['1 local worker']:.2f}x")
    return rates


if __name__ == "__main__":
    main()
