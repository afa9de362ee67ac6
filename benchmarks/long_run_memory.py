"""Resident memory against simulated time: model I at a 1 ms output interval, one long run.

One ``piezofmu simulate`` process runs to the longest length (results.h5 only, a checkpoint
every 10 s of simulated time, ``--every``). This script reads the child's resident set size
(/proc/PID/status VmRSS) each time a checkpoint shows that simulated time has passed a mark,
and at the end the child's peak (ru_maxrss, the export to HDF5 included). Constant memory
shows as a flat RSS column. Linux only (/proc).

    python benchmarks/long_run_memory.py [--marks 10 100 1000] [--format hdf5]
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


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def checkpoint(out: Path) -> dict | None:
    try:
        return json.loads((out / "spool" / "checkpoint.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--marks", type=float, nargs="+", default=[10, 100, 1000])
    parser.add_argument("--format", default="hdf5", choices=("csv", "hdf5", "both"))
    parser.add_argument("--every", type=float, default=10.0,
                        help="simulated seconds between checkpoints (the RSS samples)")
    args = parser.parse_args()
    marks = sorted(args.marks)
    print(f"model I ({CONFIG.name}), output every 1 ms, format {args.format}, one run of "
          f"{marks[-1]:g} s")
    print(f"{'simulated (s)':>14}{'wall (s)':>10}{'rows':>10}{'impacts':>9}{'RSS (MB)':>10}",
          flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        start = time.perf_counter()
        child = subprocess.Popen(
            [sys.executable, "-m", "piezofmu.cli", "simulate", str(CONFIG), "--out", str(out),
             "-q", "--set", f"simulation.stop_time_s={marks[-1]}",
             "--set", "simulation.output_interval_s=1e-3",
             "--set", f"output.checkpoint_interval_s={args.every}",
             "--set", "output.checkpoint_wall_s=0",
             "--set", f'output.format="{args.format}"'], stderr=subprocess.PIPE, text=True)
        pending = list(marks)
        while child.poll() is None and pending:
            saved = checkpoint(out)
            if saved and saved["time"] >= pending[0] * (1 - 1e-9):
                rss = rss_mb(child.pid)
                counts = saved["store"]["counts"]
                impacts = saved["master"]["stats"]["events"]["impact"]
                while pending and saved["time"] >= pending[0] * (1 - 1e-9):
                    pending.pop(0)
                print(f"{saved['time']:>14g}{time.perf_counter() - start:>10.1f}"
                      f"{counts['timeseries']:>10d}{impacts:>9d}{rss:>10.1f}", flush=True)
            time.sleep(0.2)
        child.wait()
        if child.returncode:
            raise SystemExit(child.stderr.read())
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        summary = json.loads((out / "summary.json").read_text())
        print(f"done in {time.perf_counter() - start:.1f} s wall, {summary['impacts']} impacts; "
              f"peak RSS of the run, export included: {peak:.1f} MB")


if __name__ == "__main__":
    main()
