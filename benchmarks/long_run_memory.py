"""Resident memory against simulated time: model I at a 1 ms output interval.

Each length runs in a fresh process (``piezofmu simulate``, results.h5 only, checkpoints
every 60 s of wall time as by default) and the child's peak resident set size (ru_maxrss)
(its own ru_maxrss) is printed with its wall time, rows and impacts. Constant memory shows as a flat RSS column.

    python benchmarks/long_run_memory.py [--lengths 10 100 1000] [--format hdf5]
"""
import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CONFIG = Path(__file__).resolve().parent.parent / "examples" / "model1_bounce.toml"
# the child runs the CLI in-process and reports its own peak RSS (kB on Linux)
CHILD = ("import resource, sys; from piezofmu.cli import main; rc = main(sys.argv[1:]); "
         "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss); sys.exit(rc)")


def run(stop_time_s: float, fmt: str, out: Path) -> dict:
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", CHILD, "simulate", str(CONFIG),
                           "--out", str(out), "-q",
                           "--set", f"simulation.stop_time_s={stop_time_s}",
                           "--set", "simulation.output_interval_s=1e-3",
                           "--set", f'output.format="{fmt}"'], capture_output=True, text=True)
    wall = time.perf_counter() - start
    if done.returncode:
        raise SystemExit(done.stderr)
    rss_kb = int(done.stdout.split()[-1])
    summary = json.loads((out / "summary.json").read_text())
    counts = json.loads((out / "spool" / "checkpoint.json").read_text())["store"]["counts"]
    return {"simulated_s": stop_time_s, "wall_s": wall, "peak_rss_mb": rss_kb / 1024,
            "rows": counts["timeseries"],
            "impacts": summary["impacts"]}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lengths", type=float, nargs="+", default=[10, 100, 1000])
    parser.add_argument("--format", default="hdf5", choices=("csv", "hdf5", "both"))
    args = parser.parse_args()
    print(f"model I ({CONFIG.name}), output every 1 ms, format {args.format}")
    print(f"{'simulated (s)':>14}{'wall (s)':>10}{'rows':>10}{'impacts':>9}{'peak RSS (MB)':>15}")
    with tempfile.TemporaryDirectory() as tmp:
        for length in sorted(args.lengths):
            r = run(length, args.format, Path(tmp) / f"run{length:g}")
            print(f"{r['simulated_s']:>14g}{r['wall_s']:>10.1f}{r['rows']:>10d}"
                  f"{r['impacts']:>9d}{r['peak_rss_mb']:>15.1f}", flush=True)


if __name__ == "__main__":
    main()
