"""The piezofmu command line: simulate, demo, analyses, sweeps, FMU build and SSP export.

Exit codes: 0 success, 2 bad input or an FMU error (one line naming the cause), 130 stopped
by Ctrl-C or SIGTERM (one line naming what was interrupted), 1 a sweep with failed points or
another failure.

In the command (``piezofmu``, ``python -m piezofmu...``), this module notes a stop first
thing when imported, and ``main`` installs the signal handler before it imports the
commands' modules (numpy, scipy and fmpy take ~0.3 s): a stop at any time after Python's
own start-up (the first ~0.1 s, before this module) ends with its one line. Signals the
caller ignores stay ignored.
"""
import os as _os
import signal as _signal
import sys


def _note_stop(signum, frame):
    _stops.append(signum)


#: the interpreter's options that take the next word as their value
_VALUED_OPTIONS = ("-W", "-X", "--check-hash-based-pycs")


def _is_the_program() -> bool:
    """Is this process the piezofmu command (the ``piezofmu`` script, ``python -m piezofmu``
    or ``python -m piezofmu.<module>``), not a program that imports the CLI (pytest, a
    notebook, ``python -m`` of another package)? Read from the interpreter's own command
    line: while runpy imports a ``-m`` target's packages nothing else tells yet."""
    words = iter(sys.orig_argv[1:])
    for word in words:
        if word in _VALUED_OPTIONS:
            next(words, None)
        elif word.startswith("-m"):
            module = word[2:] or next(words, "")
            return module == "piezofmu" or module.startswith("piezofmu.")
        elif word.startswith("-c") or word == "-":
            return False
        elif not word.startswith("-"):          # a script
            return _os.path.basename(word) == "piezofmu"
    return False


# First of all, in the command: a stop before ``main`` installs its handler (this module's
# imports, a command module's, main's own) is noted, and ``main`` ends with its line.
# Signals the caller ignores stay ignored.
_stops: list = []
if _is_the_program():
    for _sig in (_signal.SIGINT, _signal.SIGTERM):
        if _signal.getsignal(_sig) is not _signal.SIG_IGN:
            _signal.signal(_sig, _note_stop)    # after main too: a stop while the
                                                # process exits keeps main's exit code

import argparse  # noqa: E402
import json  # noqa: E402
from pathlib import Path  # noqa: E402


def _overrides(pairs):
    """--set section.key=value (value parsed as TOML: numbers, true/false, "strings");
    an empty value removes the key (to switch excitation.kind, say)."""
    from ..run.config import ConfigError, tomllib
    out = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or "." not in key:
            raise ConfigError(f"--set expects section.key=value, got {pair!r}")
        if not value.strip():
            out[key.strip()] = None        # load_config drops the key
            continue
        try:
            out[key.strip()] = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            out[key.strip()] = value.strip()
    return out


def cmd_build(args):
    from ..packaging.cache import build_fmus
    for path in build_fmus(args.out):
        if not args.quiet:
            print(path)
    return 0


def cmd_simulate(args):
    from ..run.config import load_config
    from ..run.simulation import simulate
    config = load_config(args.config, _overrides(args.set))
    result = simulate(config, out_dir=args.out, fmu_dir=args.fmu_dir,
                      progress=False if args.quiet else None, resume=args.resume,
                      max_output_gb=args.max_output_gb)
    s = result.summary
    for warning in s.get("warnings", []):
        print(f"piezofmu: warning: {warning}", file=sys.stderr)
    if not args.quiet:
        print(json.dumps({k: s[k] for k in ("average_power_w", "energy_j", "impacts",
                                            "simulated_time_s")}, indent=2))
        print(f"results in {args.out}")
    if args.plot and len(result.time) > 1:
        paths = result.plot(args.out / "figures")
        if not args.quiet:
            print(f"figures in {paths[0].parent}")
    if result.error:
        print(f"piezofmu: error: {result.error} (results up to t = "
              f"{s['simulated_time_s']:.6g} s written to {args.out})", file=sys.stderr)
        return 2
    return 0


def cmd_direct(args):
    """With no --frequency: the dissertation's case (1.6 Hz, Q = 20 mm, Fig. 3.A1) and the
    bimorph's resonance under a 1 m/s^2 (0.1 g) base acceleration."""
    import math
    from ..studies import direct
    from ..packaging.cache import ensure_fmus
    from .checks import check_direct
    check_direct(args)
    fmu = ensure_fmus(args.fmu_dir) / "PiezoBimorph.fmu"
    if args.frequency is not None:
        cases = [(args.frequency, 0.02 if args.amplitude is None else args.amplitude)]
    else:
        resonance = direct.natural_frequency_hz()
        cases = [(1.6, 0.02), (resonance, 1.0 / (2 * math.pi * resonance) ** 2)]
    runs = [direct.run(fmu, frequency, amplitude, args.resistance)
            for frequency, amplitude in cases]
    if not args.quiet:      # the same bimorph on its optimal load, for a fair comparison
        best = [direct.run(fmu, frequency, amplitude,
                           direct.optimal_resistance(frequency, amplitude))
                for frequency, amplitude in cases]
        for run, fair in zip(runs, best):
            print(direct.describe(run))
            print("  on its optimal load (closed form): " + direct.describe(fair))
    if args.plot:
        from ..run import figures
        paths = figures.direct_response(runs, args.out)
        if not args.quiet:
            print(f"figures in {paths[0].parent}")
    return 0


def cmd_demo(args):
    from ..studies import demo
    config = args.config or demo.DEFAULT_CONFIG
    demo.run(args.out, config, _overrides(args.set), progress=False if args.quiet else None,
             echo=(lambda *a, **k: None) if args.quiet else print)
    return 0


def cmd_export_ssp(args):
    from ..packaging import ssp
    from ..run.config import ConfigError, load_config
    config = load_config(args.config, _overrides(args.set))
    try:
        path = ssp.export_ssp(config, args.out, fmu_dir=args.fmu_dir,
                              contact_stiffness=args.contact_stiffness,
                              step_size=args.step_size)
    except ValueError as error:
        raise ConfigError(str(error)) from None
    if not args.quiet:
        extra = "" if config["excitation"]["kind"] == "sine" else ", BaseExcitation"
        print(f"{path}: SSP 1.0 system of DrivingBeam, PiezoBimorph, ImpactController{extra} and "
              f"ContactForce (k_c = {args.contact_stiffness:g} N/m^1.5); run it with e.g. "
              f"libcosimpy CosimExecution.from_ssp_file")
    return 0


def _common(default=argparse.SUPPRESS):
    """Options every command takes, before or after its name: a subcommand's -q must not
    reset (with its default) a -q given before the command, hence SUPPRESS there."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-q", "--quiet", action="store_true", default=default,
                        help="print only errors; no progress bars")
    return common


def _config_options():
    options = argparse.ArgumentParser(add_help=False)
    options.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                         help="override a config value (repeatable)")
    return options


def _fmu_dir_option(sub):
    sub.add_argument("--fmu-dir", type=Path, default=None,
                     help="folder of built FMUs (default: a cache, built when missing)")


def parser():
    common, config = _common(), _config_options()
    p = argparse.ArgumentParser(prog="piezofmu", description=__doc__, parents=[_common(False)],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    b = sub.add_parser("build", parents=[common], help="build the FMUs")
    b.add_argument("--out", type=Path, default=None,
                   help="output folder (default: the cache the other commands use)")
    b.set_defaults(run=cmd_build)

    s = sub.add_parser("simulate", parents=[common, config],
                       help="co-simulate a config through the FMUs")
    s.add_argument("config", type=Path)
    s.add_argument("--out", type=Path, required=True, help="folder for the results")
    _fmu_dir_option(s)
    s.add_argument("--max-output-gb", type=float, default=None, metavar="GB",
                   help="refuse a run whose timeseries would be larger (default 1)")
    s.add_argument("--plot", action="store_true",
                   help="also write the standard figures into OUT/figures")
    s.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its last checkpoint")
    s.set_defaults(run=cmd_simulate)

    m = sub.add_parser("demo", parents=[common, config],
                       help="controlled vs uncontrolled vs directly excited, with plots")
    m.add_argument("--out", type=Path, default=Path("out/demo"))
    m.add_argument("--config", type=Path, default=None,
                   help="harvester config (default examples/model2_low_frequency.toml)")
    m.set_defaults(run=cmd_demo)

    d = sub.add_parser("direct", parents=[common],
                       help="the directly excited bimorph (PiezoBimorph FMU alone)")
    d.add_argument("--frequency", type=float, default=None,
                   help="Hz (default: 1.6 Hz at Q = 20 mm, then its resonance at 0.1 g)")
    d.add_argument("--amplitude", type=float, default=None,
                   help="base amplitude, m (default 0.02 with --frequency)")
    d.add_argument("--resistance", type=float, default=33e3, help="load, ohm")
    _fmu_dir_option(d)
    d.add_argument("--plot", action="store_true",
                   help="write the voltage over the last ten periods into --out")
    d.add_argument("--out", type=Path, default=Path("out/direct"),
                   help="folder for the figures of --plot (default out/direct)")
    d.set_defaults(run=cmd_direct)

    from ..packaging.ssp import DEFAULT_CONTACT_STIFFNESS
    x = sub.add_parser("export-ssp", parents=[common, config],
                       help="SSP 1.0 archive with a compliant ContactForce FMU, for other tools")
    x.add_argument("config", type=Path)
    x.add_argument("--out", type=Path, required=True, help="the archive to write (.ssp)")
    x.add_argument("--contact-stiffness", type=float, default=DEFAULT_CONTACT_STIFFNESS,
                   help="Hunt-Crossley stiffness k_c, N/m^1.5")
    x.add_argument("--step-size", type=float, default=None,
                   help="fixed communication step, s (default: resolves a contact)")
    _fmu_dir_option(x)
    x.set_defaults(run=cmd_export_ssp)

    from .analysis import add_commands
    from .sweep import add_sweep_command
    for register in (add_commands, add_sweep_command):
        register(sub, parents=[common, config])
    return p


def interrupted_line(command: str, stop: KeyboardInterrupt) -> str:
    """The one line of a command stopped by SIGINT/SIGTERM: what was interrupted, where,
    and where what was simulated is written (``run.signals.Interrupted``)."""
    message = str(stop) or f"{command} interrupted"
    run, folder = getattr(stop, "run", None), getattr(stop, "folder", None)
    if command != "simulate" and not message.startswith(f"{command} "):
        message = f"{command}: " + (f"run '{run}' " if run else "") + message
    return f"piezofmu: {message}" + (f"; what was simulated is in {folder}" if folder else "")


def _named_command(argv) -> str:
    """The command a command line names, before it is parsed: its first word."""
    return next((word for word in argv if not word.startswith("-")), "piezofmu")


def main(argv=None) -> int:
    """The ``piezofmu`` command; its exit code, with one line on stderr for bad input, an
    FMU error, a stop or another failure (the module doc)."""
    from ..run.signals import Interrupted, interrupt_on_signals
    argv = list(sys.argv[1:] if argv is None else argv)
    command = _named_command(argv)
    try:
        with interrupt_on_signals(command):    # before the slow imports
            if _stops:      # noted before the handler was there (``_note_stop``)
                raise Interrupted(f"{command} interrupted by "
                                  f"{_signal.Signals(_stops[0]).name}")
            args = parser().parse_args(argv)
            from .checks import check_paths
            check_paths(args)
            return args.run(args)
    except KeyboardInterrupt as stop:   # SIGINT or SIGTERM (run.signals.interrupt_on_signals)
        print(interrupted_line(command, stop), file=sys.stderr)
        return 130
    except Exception as error:  # noqa: BLE001 - the command's one error handling
        return _failed(error)


def _failed(error: Exception) -> int:
    """The exit code of a command that raised ``error``, its one line on stderr: 2 for bad
    input (ConfigError), a path the checks could not foresee or an FMU that failed to load
    or instantiate; 1 for anything else."""
    from ..cosim.instance import FmuError
    from ..run.config import ConfigError
    if isinstance(error, (ConfigError, FmuError)):
        print(f"piezofmu: error: {error}", file=sys.stderr)
        return 2
    if isinstance(error, OSError):
        print(f"piezofmu: error: {error.filename or ''}: {error.strerror or error}",
              file=sys.stderr)
        return 2
    print(f"piezofmu: run failed: {type(error).__name__}: {error}", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
