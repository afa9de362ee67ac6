"""The FMU cache: built FMUs kept per source hash, built on first use."""
import os
from pathlib import Path

from . import build as fmu_build


def fmu_cache_dir() -> Path:
    """Where built FMUs are kept: $PIEZOFMU_FMU_DIR, else a per-source-hash user cache."""
    if os.environ.get("PIEZOFMU_FMU_DIR"):
        return Path(os.environ["PIEZOFMU_FMU_DIR"])
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return base / "piezofmu" / "fmus" / fmu_build.source_hash()


def ensure_fmus(fmu_dir: Path | None = None) -> Path:
    """Build the FMUs into ``fmu_dir`` (default: the cache) unless they are there."""
    fmu_dir = Path(fmu_dir) if fmu_dir else fmu_cache_dir()
    if not all((fmu_dir / f"{name}.fmu").exists() for name in fmu_build.FMUS):
        fmu_build.build_all(fmu_dir)
    return fmu_dir


def build_fmus(out_dir=None) -> list[Path]:
    """Build every FMU into ``out_dir`` (default: the cache the runs use); the paths."""
    return fmu_build.build_all(Path(out_dir) if out_dir else fmu_cache_dir())
