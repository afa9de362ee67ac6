"""``piezofmu sweep``: the command line of parameter sweeps."""
import argparse
import math
import sys
from pathlib import Path

from ..run.config import ConfigError
from ..studies.sweep import plot_sweep, run_sweep
from ..studies.sweep.grid import _check_key, axis_values


def _number(text, what):
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise ConfigError(f"{what} expects a number, got {text!r}") from None
    return value


def _count(text, what):
    try:
        value = int(text)
    except (TypeError, ValueError):
        raise ConfigError(f"{what} expects an integer, got {text!r}") from None
    if value < 1:
        raise ConfigError(f"{what} must be >= 1, got {value}")
    return value


def _range(args, suffix=""):
    """(from, to) of an axis; refused when from > to (the grid runs from low to high)."""
    start = _number(getattr(args, f"start{suffix}"), f"--from{suffix}")
    stop = _number(getattr(args, f"stop{suffix}"), f"--to{suffix}")
    if start > stop:
        raise ConfigError(f"--from{suffix} ({start:g}) is greater than --to{suffix} "
                          f"({stop:g}): give the range from low to high")
    return start, stop


def _axes_from_args(args) -> list:
    from ..run.guards import check_sweep_size
    counts = [_count(args.points, "--points")]
    if args.param2 is not None and args.points2 is not None:
        counts.append(_count(args.points2, "--points2"))
    # run_sweep refuses an oversized grid too; here before the axes' values are made
    check_sweep_size(math.prod(counts), args.max_output_gb, cli=True)
    axes = [(args.param, axis_values(*_range(args), counts[0], args.log, args.param))]
    second = (args.start2, args.stop2, args.points2)
    if args.param2 is None:
        if any(value is not None for value in second):
            raise ConfigError("--from2/--to2/--points2 need --param2")
    else:
        missing = [flag for flag, value in zip(("--from2", "--to2", "--points2"), second)
                   if value is None]
        if missing:
            raise ConfigError(f"--param2 needs {', '.join(missing)}")
        axes.append((args.param2, axis_values(*_range(args, "2"), counts[1], args.log,
                                              args.param2)))
    for key, _ in axes:
        _check_key(key, "--param")
    return axes


def cmd_sweep(args) -> int:
    """The ``sweep`` command; bad input raises ConfigError (exit code 2 in the CLI)."""
    from . import _overrides
    quiet = getattr(args, "quiet", False)
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    axes = _axes_from_args(args)
    results = args.out / "sweep.csv"
    overrides = _overrides(getattr(args, "set", None))
    try:
        rows = run_sweep(args.config, axes, results, overrides=overrides,
                         workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                         progress=not quiet, fmu_dir=args.fmu_dir,
                         max_output_gb=args.max_output_gb)
    except KeyboardInterrupt as stop:
        from . import interrupted_line
        kept = (f"; the finished points are in {results} (go on with --resume)"
                if results.exists() else "")
        print(interrupted_line("sweep", stop) + kept, file=sys.stderr)
        return 130
    plots = plot_sweep(rows, axes, args.out)
    failed = [row for row in rows if row["error"]]
    if not quiet:
        good = [row for row in rows if not row["error"] and row["average_power_w"] is not None]
        if good:
            best = max(good, key=lambda row: row["average_power_w"])
            where = ", ".join(f"{key} = {best[key]!r}" for key, _ in axes)
            print(f"best: {best['average_power_w']:.6g} W at {where}")
        print(f"{len(rows)} points in {results}")
        for path in plots:
            print(path)
    warned = [row for row in rows if row.get("warnings")]
    if warned:
        print(f"piezofmu: warning: {len(warned)} of {len(rows)} points carry warnings (see the "
              f"warnings column of {results}); first: point {warned[0]['index']}: "
              f"{warned[0]['warnings']}", file=sys.stderr)
    if failed:      # exit 1: the sweep asked for is not all there (README, exit codes)
        first = f"first: point {failed[0]['index']}: {failed[0]['error']}"
        if len(failed) == len(rows):
            print(f"piezofmu: error: all {len(rows)} points failed; {first}", file=sys.stderr)
        else:
            print(f"piezofmu: error: {len(failed)} of {len(rows)} points failed (marked in the "
                  f"error column of {results}; the others are valid); {first}",
                  file=sys.stderr)
        return 1
    return 0


def add_sweep_command(subparsers, parents=None):
    """Register ``sweep`` on an argparse subparsers object; runs through ``args.run``.

    ``parents``: the main CLI's shared option parsers (-q/--quiet and --set); without them
    the command adds those two options itself."""
    if parents is None:
        own = argparse.ArgumentParser(add_help=False)
        own.add_argument("-q", "--quiet", action="store_true",
                         help="print only errors; no progress bar")
        own.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                         help="override a config value for every point (repeatable)")
        parents = [own]
    s = subparsers.add_parser(
        "sweep", parents=list(parents),
        help="run a config over a 1-D or 2-D grid of parameter values",
        description="Run CONFIG at every point of a grid of one or two config keys, in "
                    "parallel, writing OUT/sweep.csv (one row per point, appended as they "
                    "finish, sorted at the end) and the plots. --resume continues an "
                    "interrupted sweep in the same OUT.")
    s.add_argument("config", type=Path)
    s.add_argument("--param", required=True, metavar="KEY",
                   help="dotted config key to sweep, e.g. excitation.frequency_hz")
    s.add_argument("--from", dest="start", required=True, metavar="A", help="first value")
    s.add_argument("--to", dest="stop", required=True, metavar="B", help="last value")
    s.add_argument("--points", required=True, metavar="N", help="number of values (>= 1)")
    s.add_argument("--param2", default=None, metavar="KEY", help="second key (2-D grid)")
    s.add_argument("--from2", dest="start2", default=None, metavar="A")
    s.add_argument("--to2", dest="stop2", default=None, metavar="B")
    s.add_argument("--points2", default=None, metavar="N")
    s.add_argument("--log", action="store_true", help="geometric spacing (every axis)")
    s.add_argument("--out", type=Path, default=Path("out") / "sweep",
                   help="folder for sweep.csv and the plots (default out/sweep)")
    s.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: the number of CPUs)")
    s.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run on this Dask cluster instead of local processes")
    s.add_argument("--resume", action="store_true",
                   help="keep the points already in OUT/sweep.csv, run only the missing")
    s.add_argument("--fmu-dir", type=Path, default=None,
                   help="folder of built FMUs (default: a cache, built when missing)")
    s.add_argument("--max-output-gb", type=float, default=None, metavar="GB",
                   help="refuse a sweep whose results file would be larger (default 1)")
    s.set_defaults(run=cmd_sweep)
    return s


def main(argv=None) -> int:
    """``python -m piezofmu.cli.sweep CONFIG --param KEY ...``: ``piezofmu sweep ...``."""
    from . import main as cli_main
    argv = list(sys.argv[1:] if argv is None else argv)
    return cli_main(argv if argv[:1] == ["sweep"] else ["sweep", *argv])


if __name__ == "__main__":
    sys.exit(main())
