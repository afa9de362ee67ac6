"""Run configuration: a TOML file, loaded and validated by ``load_config``.

The schema below is the documentation: every key with its type, unit (in its name), allowed
range and default (``REQUIRED`` when it must be given). Unknown keys, missing required keys
and values out of range raise ``ConfigError`` naming the key. Physics-level checks (for
example a slider crank that cannot close, or an initial state with the tips overlapping:
``run.guards.check_initial_state``) are run at load.

Every number is bounded to where the model means something: a linear beam of a bench-top
harvester (tips within 0.5 m, speeds within 100 m/s, amplitudes up to 0.2 m, voltages within
10 kV, event tolerances no coarser than 1 us; masses 0.1 mg to 100 t and stiffnesses up to
1e12 N/m, so that a beam can stand for a rigid stop: the ledger still closes to 1e-12 there).
Outside the bounds the key is an error. Combinations that stay inside the bounds but may
still mislead are warned at run time (``run.guards.config_warnings``: a step longer than
the periods it must resolve, ``piezo.backward_coupling = false``); the output size is
checked before a run (``run.guards.check_output_size``).
"""
from dataclasses import dataclass
import math
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from . import excitation as exc

REQUIRED = object()
#: required when parameters_from = "values", ignored with "geometry"
LUMPED_VALUE = object()
MODES = ("bounce", "controlled", "pluck")
STRUCTURAL = ("lumped", "euler_bernoulli")
SOURCES = ("values", "geometry")


class ConfigError(ValueError):
    """A configuration problem, with the dotted key it concerns in the message."""


@dataclass(frozen=True)
class Key:
    default: object = REQUIRED
    kind: type = float
    low: float | None = None        # inclusive bound unless open_low
    high: float | None = None
    open_low: bool = False
    open_high: bool = False
    choices: tuple = ()
    doc: str = ""


def _in(low, high, default=REQUIRED, doc="", open_low=False):
    """A number in [low, high] (``(low, high]`` with ``open_low``)."""
    return Key(default, float, low, high, open_low=open_low, doc=doc)


#: bounds shared by several keys (SI units)
_LENGTH = (1e-5, 10.0)
_DENSITY = (1.0, 1e5)
_MODULUS = (1e3, 1e13)
_POSITION = (-0.5, 0.5)
_SPEED = (-100.0, 100.0)


_BEAM_COMMON = {
    "model": Key(REQUIRED, str, choices=STRUCTURAL, doc="structural model"),
    "parameters_from": Key("values", str, choices=SOURCES,
                           doc="'values': lumped values below; 'geometry': geometry keys"),
    "mass_kg": _in(1e-7, 1e5, LUMPED_VALUE, "lumped equivalent tip mass m_eq"),
    "stiffness_n_per_m": _in(1e-3, 1e12, LUMPED_VALUE, "lumped equivalent stiffness k_eq"),
    "damping_ratio": Key(REQUIRED, float, 0.0, 1.0, open_high=True, doc="in [0, 1)"),
    "length_m": _in(*_LENGTH, 0.05), "width_m": _in(*_LENGTH, 0.01),
    "tip_mass_kg": Key(0.0, float, 0.0, 1e5, doc="point mass at the tip M_t (with "
                       "parameters_from = 'values' part of mass_kg)"),
    "base_correction": Key(True, bool, doc="lumped: Erturk-Inman correction of the base "
                           "forcing; false: a point mass on a spring"),
}

SCHEMA = {
    "excitation": {   # per-kind requirements: run/excitation.py
        "kind": Key("sine", str, choices=exc.KINDS, doc="base motion"),
        "amplitude_m": _in(0.0, 0.2, exc.BY_KIND, "base amplitude Q"),
        "frequency_hz": _in(0.0, 1e4, exc.BY_KIND, "base frequency f", open_low=True),
        "start_hz": _in(0.0, 1e4, exc.BY_KIND, "chirp: start frequency", open_low=True),
        "stop_hz": _in(0.0, 1e4, exc.BY_KIND, "chirp: stop frequency", open_low=True),
        "duration_s": _in(0.0, 1e7, exc.BY_KIND, "chirp: sweep time; random: record length",
                          open_low=True),
        "sweep": Key(exc.DEFAULTS["sweep"], str, choices=("linear", "log"),
                     doc="chirp sweep law"),
        "acceleration_m_per_s2": _in(0.0, 1e4, exc.BY_KIND,
                                     "chirp: constant acceleration amplitude"),
        "record_file": Key(exc.BY_KIND, str, doc="record: CSV, relative to the config"),
        "time_column": Key(exc.DEFAULTS["time_column"], str,
                           doc="record: header or 0-based index"),
        "acceleration_column": Key(exc.DEFAULTS["acceleration_column"], str,
                                   doc="record: header or index"),
        "scale": _in(-1e6, 1e6, exc.DEFAULTS["scale"], "record: factor on the samples"),
        "psd_m2_per_s4_per_hz": _in(0.0, 1e6, exc.BY_KIND, "random: one-sided acceleration PSD",
                                    open_low=True),
        "band_hz": Key(exc.BY_KIND, list, doc="random: [lo, hi]"),
        "seed": Key(exc.DEFAULTS["seed"], int, doc="random: generator seed, >= 0"),
    },
    "driving_beam": {
        **_BEAM_COMMON,
        "thickness_m": _in(*_LENGTH, 5e-4), "density_kg_per_m3": _in(*_DENSITY, 1200.0),
        "youngs_modulus_pa": _in(*_MODULUS, 2.5e9),
        "base_excited": Key(True, bool, doc="the clamp follows the base motion"),
    },
    "piezo": {
        **_BEAM_COMMON,
        "length_m": _in(*_LENGTH, 0.0508), "width_m": _in(*_LENGTH, 0.0318),
        "coupling_n_per_v": _in(-1.0, 1.0, LUMPED_VALUE, "theta for the tip coordinate"),
        "capacitance_f": _in(1e-15, 1.0, LUMPED_VALUE, "C_p"),
        "resistance_ohm": _in(1e-3, 1e12, doc="load R"),
        "base_excited": Key(False, bool, doc="directly excited bimorph"),
        "backward_coupling": Key(True, bool, doc="theta v acts on the mechanics"),
        "piezo_thickness_m": _in(*_LENGTH, 2.6e-4),
        "substrate_thickness_m": _in(*_LENGTH, 1.4e-4),
        "piezo_density_kg_per_m3": _in(*_DENSITY, 7800.0),
        "substrate_density_kg_per_m3": _in(*_DENSITY, 9000.0),
        "piezo_youngs_modulus_pa": _in(*_MODULUS, 66e9),
        "substrate_youngs_modulus_pa": _in(*_MODULUS, 105e9),
        "d31_m_per_v": _in(-1e-8, 1e-8, -190e-12),
        "permittivity_t_f_per_m": _in(8.8e-12, 1e-6, 1500 * 8.854187817e-12 + 190e-12**2 * 66e9),
    },
    "contact": {
        "mode": Key(REQUIRED, str, choices=MODES),
        "restitution": Key(REQUIRED, float, 0.0, 1.0, doc="Newton coefficient e in [0, 1]"),
        "gap_m": _in(0.0, 0.5, doc="delta: driving tip below piezo tip"),
        "stick_velocity_m_per_s": _in(1e-12, 1.0, 1e-6,
                                      "impacts slower than this end in sticking"),
    },
    "controller": {
        "pinion_radius_m": _in(1e-6, 1.0, 2.0e-3 / (math.pi / 2)),
        "crank_radius_m": _in(1e-6, 1.0, 1.0e-3),
        "rod_length_m": _in(1e-6, 1.0, 1.0e-3), "crank_offset_m": _in(-1.0, 1.0, 0.0),
        "crank_angle_at_rest_rad": _in(-2 * math.pi, 2 * math.pi, -math.pi / 2),
        "lever_gain": _in(1e-3, 1e3, 2.0),
        "engage_offset_m": _in(-1.0, 1.0, 3.0e-3),
    },
    "simulation": {
        "stop_time_s": _in(0.0, 1e7, open_low=True),
        "output_interval_s": _in(1e-9, 1e7),
        "event_tolerance_s": _in(1e-15, 1e-6, 1e-12, "impact times to this accuracy"),
        "max_step_s": _in(1e-7, 1.0, 1e-3, "longest communication step (event detection)"),
        "predict_events": Key(False, bool, doc="near a contact, step to the zero of the gap's "
                              "Taylor bound from the FMUs' output derivatives instead of "
                              "stepping and rolling back (slower on piezofmu's own FMUs, "
                              "whose rollbacks are cheap: README 'Measured figures')"),
    },
    "output": {   # what is written and when checkpoints are taken (README "Long runs")
        "format": Key("csv", str, choices=("csv", "hdf5", "both"),
                      doc="CSV files, results.h5, or both"),
        "record": Key("full", str, choices=("full", "statistics"),
                      doc="'statistics': windows, impacts and phases only, no rows"),
        "window_s": _in(0.0, 1e7, 0.0, "statistics window; 0: one base period (sine), else 1 s"),
        "checkpoint_interval_s": _in(0.0, 1e7, 0.0,
                                     "simulated time between checkpoints; 0: none"),
        "checkpoint_wall_s": _in(0.0, 1e7, 60.0, "wall time between checkpoints; 0: none"),
    },
    "initial": {
        "driving_z_m": _in(*_POSITION), "driving_zdot_m_per_s": _in(*_SPEED),
        "piezo_z_m": _in(*_POSITION), "piezo_zdot_m_per_s": _in(*_SPEED),
        "voltage_v": _in(-1e4, 1e4),
    },
}
OPTIONAL_SECTIONS = ("controller", "output")


def _check(section: str, name: str, key: Key, value):
    where = f"{section}.{name}"
    if key.kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
        return value
    if key.kind is list:
        return list(value) if isinstance(value, (list, tuple)) else value  # checked by kind
    if key.kind is int:
        return value                                                        # checked by kind
    if key.kind is str and not key.choices:
        if not isinstance(value, (str, int)) or isinstance(value, bool) or value == "":
            raise ConfigError(f"{where} must be a non-empty string, got {value!r}")
        return str(value)
    if key.kind is str:
        if value not in key.choices:
            raise ConfigError(f"{where} must be one of {', '.join(key.choices)}, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where} must be a number, got {value!r}")
    value = float(value)
    low = "-inf" if key.low is None else repr(key.low)
    high = "inf" if key.high is None else repr(key.high)
    span = f"{'(' if key.open_low or key.low is None else '['}{low}, {high}" \
           f"{')' if key.open_high or key.high is None else ']'}"
    bad = (not math.isfinite(value)
           or (key.low is not None and (value < key.low or (key.open_low and value == key.low)))
           or (key.high is not None and (value > key.high
                                         or (key.open_high and value == key.high))))
    if bad:
        raise ConfigError(f"{where} must be in {span}, got {value!r}")
    return value


def validate(raw: dict, base_dir=None) -> dict:
    """Check ``raw`` (parsed TOML) against SCHEMA; return it with defaults filled in.

    ``base_dir``: the folder relative paths (excitation.record_file) are taken from.
    """
    unknown = set(raw) - set(SCHEMA)
    if unknown:
        raise ConfigError(f"unknown section [{sorted(unknown)[0]}]; known: {', '.join(SCHEMA)}")
    config = {}
    for section, keys in SCHEMA.items():
        given = raw.get(section)
        if given is None:
            if section not in OPTIONAL_SECTIONS:
                raise ConfigError(f"missing section [{section}]")
            given = {}
        if not isinstance(given, dict):
            raise ConfigError(f"[{section}] must be a table")
        extra = set(given) - set(keys)
        if extra:
            raise ConfigError(f"unknown key {section}.{sorted(extra)[0]}")
        config[section] = {}
        by_values = given.get("parameters_from", "values") == "values"
        for name, key in keys.items():
            if name not in given or (given[name] is None and key.default is exc.BY_KIND):
                if key.default is exc.BY_KIND:   # (None: a validated config, validated again)
                    config[section][name] = None      # required or not: excitation.check
                    continue
                if key.default is REQUIRED or (key.default is LUMPED_VALUE and by_values):
                    raise ConfigError(f"missing key {section}.{name}")
                # unused with geometry; 1.0 keeps the FMU's lumped parameters valid
                config[section][name] = 1.0 if key.default is LUMPED_VALUE else key.default
            else:
                config[section][name] = _check(section, name, key, given[name])
    try:
        exc.check(config["excitation"], raw["excitation"], base_dir,
                  config["simulation"]["stop_time_s"])
    except exc.ExcitationError as error:
        raise ConfigError(str(error)) from None
    _check_physics(config)
    return config


def _check_physics(config: dict):
    """Run the physics constructors once so that their range errors surface at load (not
    the beams' stepping machinery, which checks nothing more: ``wiring.checked_models``)."""
    from .guards import check_initial_state
    from .wiring import checked_models
    try:
        models = checked_models(config)
    except (ValueError, ArithmeticError) as error:
        raise ConfigError(str(error)) from None
    sim = config["simulation"]
    if sim["output_interval_s"] > sim["stop_time_s"]:
        raise ConfigError("simulation.output_interval_s must be <= simulation.stop_time_s")
    check_initial_state(config, models)


def load_config(path, overrides: dict | None = None, raw: dict | None = None) -> dict:
    """Load and validate a TOML config; ``overrides`` maps 'section.key' to values (None
    removes the key). ``raw``: the file's TOML as ``read_toml(path)`` gave it, for a caller
    that loads one file with many overrides (a sweep; it is not changed)."""
    path = Path(path)
    raw = read_toml(path) if raw is None else \
        {name: dict(table) if isinstance(table, dict) else table for name, table in raw.items()}
    for dotted, value in (overrides or {}).items():
        section, _, name = dotted.partition(".")
        if value is None:       # None removes the key (e.g. amplitude_m when kind changes)
            raw.get(section, {}).pop(name, None)
        else:
            raw.setdefault(section, {})[name] = value
    return validate(raw, path.parent)


def read_toml(path) -> dict:
    """The parsed TOML of a config file (ConfigError naming what is wrong with the file)."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"config file {path} not found") from None
    except IsADirectoryError:
        raise ConfigError(f"config {path} is a folder, not a TOML file") from None
    except UnicodeDecodeError as error:
        raise ConfigError(f"config {path} is not UTF-8 text (byte {error.start})") from None
    except OSError as error:
        raise ConfigError(f"config {path}: cannot read ({error.strerror or error})") from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{path}: not valid TOML: {error}") from None
