"""A 200-point pseudo-arclength continuation of the P-1 orbit of model I; prints the wall time.

    python benchmarks/continuation_model1.py [--points 200]

Model I example (examples/model1_bounce.toml) from its P-1 orbit at 7.96 Hz towards higher
frequency, fixed step ds = 0.01 (scaled arclength), 200 points. Each point: a few Newton
corrections of the 6-unknown impact equations (analytic Jacobian, d/df by central
difference), the saltation monodromy and its eigenvalues, the admissibility scan of the
orbit and its exact power integral, and the location of every SN/PD/NS/grazing point
passed. The starting orbit (found from an exact event-driven run) is timed separately.
"""
import argparse
import time
from pathlib import Path

from piezofmu.analysis import continuation, orbits
from piezofmu.analysis.system import CoupledSystem
from piezofmu.run.config import load_config

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "model1_bounce.toml"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--points", type=int, default=200)
    p.add_argument("--ds", type=float, default=0.01)
    args = p.parse_args(argv)
    config = load_config(EXAMPLE)
    start = time.perf_counter()
    orbit = orbits.find_orbit(CoupledSystem(config, 7.96), 1)
    found = time.perf_counter() - start
    cont = continuation.Continuation(config, orbit, ds=args.ds, ds_max=args.ds)
    start = time.perf_counter()
    branch = cont.run(orbit, 1e3, max_points=args.points)
    wall = time.perf_counter() - start
    fs = [p.frequency for p in branch.points]
    print(f"start orbit (exact event-driven run + Newton): {found:.3f} s")
    print(f"continuation: {len(branch.points)} points over {min(fs):.4f}-{max(fs):.4f} Hz "
          f"in {wall:.3f} s wall ({1e3 * wall / len(branch.points):.2f} ms per point); "
          f"ends: {branch.end_reason}")
    for point in branch.special():
        print(f"  {point.label} at {point.frequency:.8g} Hz")
    return wall


if __name__ == "__main__":
    main()
