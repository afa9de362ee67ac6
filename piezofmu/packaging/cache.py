"""The FMU cache: built FMUs kept per source hash, built on first use.

Safe with concurrent first runs and killed builds: FMUs are written atomically (temporary
file and rename, ``build.write_deterministic_zip``) under an exclusive lock on the folder
(``.build.lock``), and a cached FMU is verified (a complete zip whose every member passes
its CRC, with a model description) before use; a broken one is rebuilt.
"""
import os
import time
import zipfile
import zlib
from contextlib import contextmanager
from pathlib import Path

from . import build as fmu_build

try:
    import fcntl
except ImportError:     # Windows: builds are not locked (documented as untested)
    fcntl = None


def fmu_cache_dir() -> Path:
    """Where built FMUs are kept: $PIEZOFMU_FMU_DIR, else a per-source-hash user cache."""
    if os.environ.get("PIEZOFMU_FMU_DIR"):
        return Path(os.environ["PIEZOFMU_FMU_DIR"])
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return base / "piezofmu" / "fmus" / fmu_build.source_hash()


#: FMU files found whole in this process, by (path, inode, size, mtime): a build replaces
#: a file by a rename, so one check per version suffices (it costs ~5 ms per FMU). Files
#: changed in the last seconds are checked every time (timestamps may be coarse).
_verified: set = set()
_SETTLED_S = 2.0


def fmu_is_usable(path: Path) -> bool:
    """Is ``path`` a whole FMU archive (every member's CRC right, a model description)?"""
    try:
        stat = os.stat(path)
        key = (str(path), stat.st_ino, stat.st_size, stat.st_mtime_ns)
        if key in _verified:
            return True
        with zipfile.ZipFile(path) as archive:
            whole = ("modelDescription.xml" in archive.namelist()
                     and archive.testzip() is None)
    except (OSError, zipfile.BadZipFile, EOFError, ValueError, zlib.error):
        return False
    if whole and time.time() - stat.st_mtime > _SETTLED_S:
        _verified.add(key)
    return whole


@contextmanager
def _build_lock(fmu_dir: Path):
    """Exclusive lock on ``fmu_dir`` for the time of a build (blocks other builders)."""
    if fcntl is None:
        yield
        return
    with open(fmu_dir / ".build.lock", "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _missing(fmu_dir: Path) -> list[str]:
    return [name for name in fmu_build.FMUS if not fmu_is_usable(fmu_dir / f"{name}.fmu")]


def ensure_fmus(fmu_dir: Path | None = None) -> Path:
    """Build the FMUs into ``fmu_dir`` (default: the cache) unless they are there, whole."""
    fmu_dir = Path(fmu_dir) if fmu_dir else fmu_cache_dir()
    if not _missing(fmu_dir):
        return fmu_dir
    fmu_dir.mkdir(parents=True, exist_ok=True)
    with _build_lock(fmu_dir):
        for name in _missing(fmu_dir):      # again: another process may have built them
            fmu_build.build_one(name, fmu_dir)
    return fmu_dir


def build_fmus(out_dir=None) -> list[Path]:
    """Build every FMU into ``out_dir`` (default: the cache the runs use); the paths."""
    out = Path(out_dir) if out_dir else fmu_cache_dir()
    out.mkdir(parents=True, exist_ok=True)
    with _build_lock(out):
        return fmu_build.build_all(out)
