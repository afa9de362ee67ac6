"""Checks of command-line paths and options before a command runs: each failure is a
ConfigError naming the option (one line, exit 2), never an exception's name (exit 1)."""
from pathlib import Path

from ..run.config import ConfigError

#: (command, option attribute) whose value is a file to write (the rest of --out: folders)
_FILE_OUTPUTS = {("export-ssp", "out")}


def _flag(attribute: str) -> str:
    return "--" + attribute.replace("_", "-")


def _file_to_write(flag: str, path: Path):
    if path.is_dir():
        raise ConfigError(f"{flag} {path} is a folder; give a file name")
    if not path.parent.is_dir():
        raise ConfigError(f"{flag} {path}: the folder {path.parent} does not exist")


def _folder_to_write(flag: str, path: Path):
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{flag} {path} is a file, not a folder")
    existing = next((p for p in [path, *path.parents] if p.exists()), None)
    if existing is not None and not existing.is_dir():
        raise ConfigError(f"{flag} {path}: {existing} is a file, not a folder")


def check_paths(args):
    """Check the path options an argparse namespace carries (by their names)."""
    config = getattr(args, "config", None)
    if isinstance(config, Path) and config.is_dir():
        raise ConfigError(f"config {config} is a folder, not a TOML file")
    fmu_dir = getattr(args, "fmu_dir", None)
    if fmu_dir is not None:
        if fmu_dir.exists() and not fmu_dir.is_dir():
            raise ConfigError(f"--fmu-dir {fmu_dir} is a file, not a folder")
        if not fmu_dir.exists():
            raise ConfigError(f"--fmu-dir {fmu_dir} does not exist (create it, or build into "
                              f"it with: piezofmu build --out {fmu_dir})")
    for attribute in ("out", "json"):
        path = getattr(args, attribute, None)
        if not isinstance(path, Path):
            continue
        if attribute == "json" or (args.command, attribute) in _FILE_OUTPUTS:
            _file_to_write(_flag(attribute), path)
        else:
            _folder_to_write(_flag(attribute), path)


def _option(flag: str, value, section: str, name: str) -> float:
    """``value`` within the bounds of the config key ``section.name`` (SCHEMA), else a
    ConfigError naming ``flag``."""
    from ..run.config import SCHEMA, _check
    if value is None:
        raise ConfigError(f"{flag} needs a value")
    try:
        return _check(section, name, SCHEMA[section][name], value)
    except ConfigError as error:
        raise ConfigError(str(error).replace(f"{section}.{name}", flag, 1)) from None


def check_direct(args):
    """``direct``: --frequency, --amplitude and --resistance within the bounds of their
    config keys; --amplitude only with --frequency."""
    if args.frequency is None:
        if args.amplitude is not None:
            raise ConfigError("--amplitude needs --frequency (without it the default cases "
                              "run, each with its own amplitude)")
    else:
        _option("--frequency", args.frequency, "excitation", "frequency_hz")
        if args.amplitude is not None:
            _option("--amplitude", args.amplitude, "excitation", "amplitude_m")
    _option("--resistance", args.resistance, "piezo", "resistance_ohm")
