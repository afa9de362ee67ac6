"""The ``[excitation]`` section: which base motion drives the harvester, and its keys.

``kind = "sine"`` (default) keeps the internal sine of the beam FMUs (``amplitude_m``,
``frequency_hz``). The other kinds run the BaseExcitation FMU and feed its acceleration to
the beams and the controller as a first-order hold:
  * ``chirp``: ``start_hz``, ``stop_hz``, ``duration_s``, ``sweep = "linear" | "log"``, and
    ``amplitude_m`` (constant displacement) or ``acceleration_m_per_s2`` (constant
    acceleration amplitude);
  * ``record``: ``record_file`` (CSV, relative to the config file), ``time_column``,
    ``acceleration_column``, ``scale``; it must cover [0, simulation.stop_time_s];
  * ``random``: ``psd_m2_per_s4_per_hz`` (one-sided), ``band_hz = [lo, hi]``, ``seed``,
    ``duration_s`` (>= simulation.stop_time_s).
A key that the kind does not use is an error (so that a sweep over it cannot be a no-op).
The equations are in ``piezofmu.physics.excitation``.
"""
import math
from pathlib import Path

from ..physics import excitation as motions

BY_KIND = object()    # default: required by the kinds that use the key, else unused
KINDS = motions.KINDS
USES = {
    "sine": ("amplitude_m", "frequency_hz"),
    "chirp": ("start_hz", "stop_hz", "duration_s", "sweep", "amplitude_m",
              "acceleration_m_per_s2"),
    "record": ("record_file", "time_column", "acceleration_column", "scale"),
    "random": ("psd_m2_per_s4_per_hz", "band_hz", "seed", "duration_s"),
}
#: keys with a default (config.SCHEMA uses these); a key at its default is never "unused"
DEFAULTS = {"sweep": "linear", "time_column": "time", "acceleration_column": "acceleration",
            "scale": 1.0, "seed": 0}


class ExcitationError(ValueError):
    """A bad [excitation] value; config.py turns it into ConfigError."""


def check(section: dict, given: dict, base_dir: Path | None, stop_time: float):
    """Per-kind requirements of a validated section (``given``: the keys the user wrote).

    Fills in the defaults, resolves ``record_file`` against ``base_dir`` and builds the
    motion once so that a bad record or band is reported at load.
    """
    kind = section["kind"]
    uses = USES[kind]
    for name in sorted(given):
        if name != "kind" and name not in uses and given[name] is not None \
                and not (name in DEFAULTS and given[name] == DEFAULTS[name]):
            raise ExcitationError(f"excitation.{name} is not used with kind = {kind!r} "
                                  f"(its keys: {', '.join(uses)})")
    for name in uses:
        if section.get(name) is None and name not in DEFAULTS:
            if kind == "chirp" and name in ("amplitude_m", "acceleration_m_per_s2"):
                continue
            raise ExcitationError(f"missing key excitation.{name} (required with kind = "
                                  f"{kind!r})")
    if kind == "chirp":
        both = [n for n in ("amplitude_m", "acceleration_m_per_s2") if section.get(n) is not None]
        if len(both) != 1:
            raise ExcitationError("kind = 'chirp' needs exactly one of excitation.amplitude_m "
                                  "(constant displacement) and excitation.acceleration_m_per_s2 "
                                  "(constant acceleration)")
    if kind == "random":
        _check_band(section["band_hz"])
        seed = section["seed"]
        whole = isinstance(seed, int) or (isinstance(seed, float) and seed.is_integer())
        if isinstance(seed, bool) or not whole or seed < 0:
            raise ExcitationError(f"excitation.seed must be a whole number >= 0, got {seed!r}")
        section["seed"] = int(seed)     # a sweep gives floats
        if section["duration_s"] < stop_time:
            raise ExcitationError(f"excitation.duration_s = {section['duration_s']!r} s must be "
                                  f">= simulation.stop_time_s = {stop_time!r} s")
    if kind == "record":
        path = Path(section["record_file"])
        if base_dir is not None and not path.is_absolute():
            path = Path(base_dir) / path
        section["record_file"] = str(path.resolve())
    try:
        built = motion(section)
    except ValueError as error:
        raise ExcitationError(f"excitation: {error}") from None
    if kind == "record" and not (built.start <= 0.0 and built.end >= stop_time):
        raise ExcitationError(f"excitation.record_file covers [{built.start!r}, {built.end!r}] "
                              f"s; it must cover [0, simulation.stop_time_s = {stop_time!r}]")


def _check_band(band):
    ok = (isinstance(band, (list, tuple)) and len(band) == 2
          and all(isinstance(b, (int, float)) and not isinstance(b, bool) for b in band))
    if not ok or not (math.isfinite(band[0]) and math.isfinite(band[1])
                      and 0.0 <= band[0] < band[1]):
        raise ExcitationError(f"excitation.band_hz must be [lo, hi] (Hz) with 0 <= lo < hi, "
                              f"got {band!r}")


_FMU_NAMES = {"amplitude_m": "amplitude", "frequency_hz": "frequency", "start_hz": "start_hz",
              "stop_hz": "stop_hz", "duration_s": "duration", "sweep": "sweep",
              "acceleration_m_per_s2": "acceleration", "record_file": "record_file",
              "time_column": "time_column", "acceleration_column": "acceleration_column",
              "scale": "scale", "psd_m2_per_s4_per_hz": "psd", "seed": "seed"}


def fmu_parameters(section: dict) -> dict:
    """BaseExcitation parameters of a section (only those the kind uses)."""
    kind = section["kind"]
    out = {"kind": kind}
    for name in USES[kind]:
        value = section.get(name)
        if value is None:
            continue
        if name == "band_hz":
            out["band_lo"], out["band_hi"] = float(value[0]), float(value[1])
        else:
            out[_FMU_NAMES[name]] = value
    if kind == "chirp":
        out["constant"] = "displacement" if "amplitude" in out else "acceleration"
    return out


def motion(section: dict):
    """The physics motion of a validated [excitation] section."""
    params = fmu_parameters(section)
    return motions.motion_from(params.pop("kind"), **params)


def start_motion(section: dict) -> tuple[float, float]:
    """(z_base (m), zdot_base (m/s)) at t = 0: the beams' z_base_start, zdot_base_start."""
    z, zdot, _, _ = motion(section).at(0.0)
    return z, zdot


def is_external(config: dict) -> bool:
    """True when the base motion comes from the BaseExcitation FMU (kind != sine)."""
    return config["excitation"]["kind"] != "sine"


def sine_frequency(config: dict | None) -> float | None:
    """The base frequency (Hz) of a sine excitation; None for the other kinds (chirp,
    record, random: no one base frequency) and for a result without a config."""
    section = (config or {}).get("excitation") or {}
    return section.get("frequency_hz") if section.get("kind", "sine") == "sine" else None


def sine_period(config: dict | None) -> float | None:
    """One period (s) of a sine base motion, 1 / frequency_hz; None where
    ``sine_frequency`` is None."""
    frequency = sine_frequency(config)
    return 1.0 / frequency if frequency else None


def require_sine(config: dict, what: str):
    """Raise ExcitationError unless the forcing is the periodic sine ``what`` needs."""
    kind = config["excitation"]["kind"]
    if kind != "sine":
        raise ExcitationError(f"{what} needs periodic forcing (excitation.kind = 'sine'), "
                              f"got excitation.kind = {kind!r}")
