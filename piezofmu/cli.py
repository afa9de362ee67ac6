"""The ``piezofmu`` command line. Exit codes: 0 success, 2 bad input, 1 failed run."""
import argparse
import json
import sys
from pathlib import Path

from .config import ConfigError, load_config


def _overrides(pairs):
    """--set section.key=value (value parsed as TOML: numbers, true/false, "strings")."""
    from .config import tomllib
    out = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or "." not in key:
            raise ConfigError(f"--set expects section.key=value, got {pair!r}")
        try:
            out[key.strip()] = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            out[key.strip()] = value.strip()
    return out


def cmd_build(args):
    from .fmu_build import build_all
    for path in build_all(args.out):
        print(path)
    return 0


def cmd_simulate(args):
    from .simulate import simulate
    config = load_config(args.config, _overrides(args.set))
    result = simulate(config, out_dir=args.out, fmu_dir=args.fmu_dir)
    s = result.summary
    if not args.quiet:
        print(json.dumps({k: s[k] for k in ("average_power_w", "energy_j", "impacts",
                                            "simulated_time_s")}, indent=2))
        print(f"results in {args.out}")
    if result.error:
        print(f"piezofmu: error: {result.error} (results up to t = "
              f"{s['simulated_time_s']:.6g} s written to {args.out})", file=sys.stderr)
        return 2
    return 0


def parser():
    p = argparse.ArgumentParser(prog="piezofmu", description=__doc__)
    p.add_argument("-q", "--quiet", action="store_true", help="print only errors")
    sub = p.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="build the three FMUs")
    b.add_argument("--out", type=Path, default=Path("build/fmus"))
    b.set_defaults(run=cmd_build)
    s = sub.add_parser("simulate", help="co-simulate a config through the FMUs")
    s.add_argument("config", type=Path)
    s.add_argument("--out", type=Path, required=True, help="folder for the results")
    s.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override a config value (repeatable)")
    s.add_argument("--fmu-dir", type=Path, default=None,
                   help="folder of built FMUs (default: a cache, built when missing)")
    s.set_defaults(run=cmd_simulate)
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        return args.run(args)
    except ConfigError as error:
        print(f"piezofmu: error: {error}", file=sys.stderr)
        return 2
    except Exception as error:  # an FMU that failed to load or instantiate, and the like
        from .cosim.instance import FmuError
        if isinstance(error, FmuError):
            print(f"piezofmu: error: {error}", file=sys.stderr)
            return 2
        print(f"piezofmu: run failed: {type(error).__name__}: {error}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
