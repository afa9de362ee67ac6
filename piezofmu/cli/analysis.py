"""The analysis commands of the CLI: ``periodic`` and ``bifurcation``.

``add_commands(subparsers)`` registers them on the main parser (``piezofmu.cli``); ``main``
runs them on their own (``python -m piezofmu.cli.analysis periodic ...``). Exit codes:
0 success, 2 bad input or no orbit found (one line on stderr), 1 a failed run.
"""
import json
import sys
from pathlib import Path

from ..run.config import load_config
from ..run.excitation import require_sine


def _overrides(pairs):
    from . import _overrides as parse   # the main CLI's --set syntax
    return parse(pairs)


def _positive(name, value):
    if value is None or not value > 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return value


def _warn(config) -> list[str]:
    """What the power figures of ``config`` need said (stderr); the list for JSON files."""
    from ..run.guards import BACKWARD_COUPLING_WARNING
    warnings = [] if config["piezo"]["backward_coupling"] else [BACKWARD_COUPLING_WARNING]
    for warning in warnings:
        print(f"piezofmu: warning: {warning}", file=sys.stderr)
    return warnings


def _orbit_json(orbit, direct=None) -> dict:
    import numpy as np
    data = {"frequency_hz": orbit.frequency, "period": orbit.n, "impacts": orbit.m,
            "switching_points": orbit.switching_points(),
            "eigenvalues": [{"re": float(np.real(v)), "im": float(np.imag(v))}
                            for v in orbit.eigenvalues],
            "max_abs_multiplier": float(np.max(np.abs(orbit.eigenvalues))),
            "stability": orbit.stability, "admissible": bool(orbit.admissible),
            "reason": orbit.reason, "average_power_w": orbit.power,
            "post_impact_states": orbit.after.tolist(),
            "state_names": ["q_d", "q_d'", "q_p", "q_p'", "v", "s", "c"]}
    if direct is not None:
        data["direct_power_w"] = direct
    return data


def cmd_periodic(args):
    from ..analysis import power, verify
    from ..analysis.diagram import find_start
    config = load_config(args.config, _overrides(args.set))
    require_sine(config, "periodic")
    _positive("--frequency", args.frequency)
    _positive("--period", args.period)
    if args.impacts is not None:
        _positive("--impacts", args.impacts)
    orbit = find_start(config, args.frequency, args.period, args.impacts)
    direct = power.direct_power(orbit.system)
    if not getattr(args, "quiet", False):
        print(orbit.describe())
        print(f"  directly excited bimorph at the same frequency: {direct:.6g} W "
              f"(ratio {orbit.power / direct:.4g})")
    data = _orbit_json(orbit, direct)
    data["warnings"] = _warn(config)
    if args.verify:
        report = verify.cosimulate(orbit, args.verify_periods, fmu_dir=args.fmu_dir)
        rep = {k: v for k, v in report.items() if k != "result"}
        data["verify"] = rep
        quiet = getattr(args, "quiet", False)
        if not quiet:
            print(f"co-simulation ({args.verify_periods} periods through the FMUs): "
                  f"{rep['impacts']} impacts (orbit: {rep['expected_impacts']}); largest "
                  f"deviation of impact times {rep['time_deviation_periods']:.3g} T, of "
                  f"after-impact velocities {rep['velocity_deviation_relative']:.3g} (relative)")
        if rep.get("warning"):      # a warning is kept under -q, on stderr
            print(f"  note: {rep['warning']}", file=sys.stderr if quiet else sys.stdout)
        if rep.get("error"):
            print(f"piezofmu: error: co-simulation failed: {rep['error']}", file=sys.stderr)
            return 1
    if args.json:
        Path(args.json).write_text(json.dumps(data, indent=2))
        if not getattr(args, "quiet", False):
            print(f"written {args.json}")
    return 0


def cmd_bifurcation(args):
    from ..analysis import diagram
    config = load_config(args.config, _overrides(args.set))
    require_sine(config, "bifurcation")
    f0, f1 = _positive("--from", args.f_from), _positive("--to", args.f_to)
    if f0 == f1:
        raise ValueError("--from and --to must differ")
    _positive("--period", args.period)
    if args.impacts is not None:
        _positive("--impacts", args.impacts)
    _positive("--max-points", args.max_points)
    if args.brute_force:      # before the continuation, which takes minutes
        for name in ("points", "transient", "record", "workers"):
            _positive(f"--{name}", getattr(args, name))
        from ..analysis.brute_force import check_options
        check_options(args.points, args.transient, args.record)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    quiet = getattr(args, "quiet", False)
    log = (lambda *a: None) if quiet else print
    bar = None
    if not quiet and sys.stderr.isatty():      # a counter of continuation points
        from tqdm import tqdm
        bar = tqdm(delay=1.0, desc="continuation", unit=" points")
    try:
        branches = diagram.bifurcation_diagram(
            config, f0, f1, args.period, args.impacts, max_points=args.max_points,
            switch=not args.no_switch, log=log,
            on_point=(lambda orbit: bar.update(1)) if bar is not None else None)
    finally:
        if bar is not None:
            bar.close()
    _warn(config)
    csv_path = diagram.write_csv(branches, out / "branches.csv")
    files = [csv_path]
    from ..analysis import brute_force
    sweeps = brute_force.circles_after_ns(branches) if not args.no_torus else []
    if sweeps:
        files.append(brute_force.write_csv(sweeps, out / "invariant_circles.csv"))
    if args.brute_force:
        log(f"brute force: {args.points} frequencies up and down, {args.transient} "
            f"transient + {args.record} recorded periods, {args.workers} process(es)")
        swept = brute_force.brute_force(config, f0, f1, args.points, args.transient,
                                        args.record, args.workers)
        files.append(brute_force.write_csv(swept, out / "brute_force.csv"))
        sweeps += swept
    for line in brute_force.summary(sweeps):
        log(line)
    if not args.no_plots:
        files += diagram.plot(branches, out, config, (min(f0, f1), max(f0, f1)), sweeps)
    if not getattr(args, "quiet", False):
        for line in diagram.summary(branches):
            print(line)
        for path in files:
            print(f"written {path}")
    return 0


def _has(parents, option):
    return any(option in action.option_strings for parent in parents
               for action in parent._actions)


def add_commands(subparsers, parents=None):
    """Register ``periodic`` and ``bifurcation`` on an argparse subparsers object.

    ``parents``: parent parsers with options every command takes (the main CLI passes its
    -q/--quiet and --set); the options they do not provide are added here.
    """
    parents = list(parents or [])
    own_set = not _has(parents, "--set")
    own_quiet = not _has(parents, "--quiet")
    p = subparsers.add_parser(
        "periodic", parents=parents,
        help="a periodic impact orbit: switching points, stability, power")
    p.add_argument("config", type=Path)
    p.add_argument("--frequency", type=float, required=True, help="excitation frequency, Hz")
    p.add_argument("--period", type=int, default=1, help="n: excitation periods (default 1)")
    p.add_argument("--impacts", type=int, default=None,
                   help="m: impacts per n periods (default n; 2n in pluck mode)")
    p.add_argument("--json", type=Path, default=None, help="write the orbit as JSON")
    p.add_argument("--verify", action="store_true",
                   help="co-simulate the FMUs from the orbit and report the deviations")
    p.add_argument("--verify-periods", type=int, default=20)
    p.add_argument("--fmu-dir", type=Path, default=None)
    p.set_defaults(run=cmd_periodic)
    b = subparsers.add_parser(
        "bifurcation", parents=parents,
        help="continuation in frequency, bifurcations, branches.csv and plots")
    b.add_argument("config", type=Path)
    b.add_argument("--from", dest="f_from", type=float, required=True, help="start, Hz")
    b.add_argument("--to", dest="f_to", type=float, required=True, help="end, Hz")
    b.add_argument("--out", type=Path, default=Path("bifurcation"), help="output folder")
    b.add_argument("--period", type=int, default=1)
    b.add_argument("--impacts", type=int, default=None)
    b.add_argument("--max-points", type=int, default=400, help="per branch")
    b.add_argument("--no-switch", action="store_true", help="no branch switching at PD")
    b.add_argument("--no-plots", action="store_true")
    b.add_argument("--brute-force", action="store_true",
                   help="also sweep the frequency up and down (event-driven runs, transients "
                   "dropped) and draw the recorded impacts beside the branches")
    b.add_argument("--points", type=int, default=41, help="brute force: frequencies")
    b.add_argument("--transient", type=int, default=100,
                   help="brute force: periods dropped at each frequency")
    b.add_argument("--record", type=int, default=60,
                   help="brute force: periods recorded at each frequency")
    b.add_argument("--workers", type=int, default=2, help="brute force: local processes")
    b.add_argument("--no-torus", action="store_true",
                   help="do not follow the motion past Neimark-Sacker points (invariant "
                   "circles from the perturbed unstable orbits)")
    b.set_defaults(run=cmd_bifurcation)
    for sub in (p, b):
        if own_set:
            sub.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                             help="override a config value (repeatable)")
        if own_quiet:
            sub.add_argument("-q", "--quiet", action="store_true", default=None,
                             help="print only errors")
    return subparsers


def _guarded(run):
    """Bad input and 'no orbit found' -> one line on stderr, exit 2."""
    def wrapped(args):
        try:
            return run(args)
        except ValueError as error:      # ConfigError is a ValueError
            print(f"piezofmu: error: {error}", file=sys.stderr)
            return 2
    wrapped.__name__ = run.__name__
    return wrapped


cmd_periodic = _guarded(cmd_periodic)
cmd_bifurcation = _guarded(cmd_bifurcation)


def main(argv=None) -> int:
    """``python -m piezofmu.cli.analysis periodic|bifurcation ...``: ``piezofmu ...``."""
    from . import main as cli_main
    return cli_main(argv)


if __name__ == "__main__":
    sys.exit(main())
