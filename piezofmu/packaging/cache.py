"""The FMU cache: built FMUs kept per source hash, built on first use.

Safe with concurrent first runs and killed builds: FMUs are written atomically (temporary
file and rename, ``build.write_deterministic_zip``) under an exclusive lock on the folder
(``.build.lock``), and a cached FMU is verified (a complete zip whose every member passes
its CRC, with a model description) before use; a broken one is rebuilt.

A folder the cache manages (the default cache, or one ``ensure_fmus``/``build_fmus`` built
into) holds ``.extracted/``: one persistent extraction per FMU file content, named
``<Model>-<sha256[:16]>`` (``persistent_extraction``; ``cosim.library`` makes it), so that
a process does not unzip and compile the bundled sources again. When a build is made, the
extractions of FMU files no longer in the folder are removed (``_remove_old_extractions``).
"""
import os
import shutil
import zipfile
import zlib
from contextlib import contextmanager
from pathlib import Path

from . import build as fmu_build
from .versions import file_digest

try:
    import fcntl
except ImportError:     # Windows: builds are not locked (documented as untested)
    fcntl = None


EXTRACTED = ".extracted"
PART_PREFIX = ".part-"      # + pid: an extraction being made (renamed when whole)


def fmu_cache_dir() -> Path:
    """Where built FMUs are kept: $PIEZOFMU_FMU_DIR, else a per-source-hash user cache."""
    if os.environ.get("PIEZOFMU_FMU_DIR"):
        return Path(os.environ["PIEZOFMU_FMU_DIR"])
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return base / "piezofmu" / "fmus" / fmu_build.source_hash()


_verified: set = set()      # digests of the FMU files found whole in this process (a
                            # check costs ~5 ms per FMU; a digest is kept per file version)


def fmu_is_usable(path: Path) -> bool:
    """Is ``path`` a whole FMU archive (every member's CRC right, a model description)?"""
    try:
        digest = file_digest(path)
        if digest in _verified:
            return True
        with zipfile.ZipFile(path) as archive:
            whole = ("modelDescription.xml" in archive.namelist()
                     and archive.testzip() is None)
        if whole and file_digest(path) == digest:     # the checked bytes were the hashed
            _verified.add(digest)
    except (OSError, zipfile.BadZipFile, EOFError, ValueError, zlib.error):
        return False
    return whole


def _extraction_name(fmu: Path) -> str:
    """``<Model>-<sha256[:16]>``: one name per FMU file content."""
    return f"{Path(fmu).stem}-{file_digest(fmu)[:16]}"


def persistent_extraction(fmu: Path) -> Path | None:
    """Where the FMU file's persistent extraction goes, if its folder is one the cache
    manages (it has ``.extracted/``), else None (the caller extracts per process)."""
    root = Path(fmu).parent / EXTRACTED
    return root / _extraction_name(fmu) if root.is_dir() else None


def remove_dead_process_folders(parent: Path, prefix: str):
    """Remove the folders ``<prefix><pid>-*`` in ``parent`` of processes that no longer run."""
    for folder in Path(parent).glob(f"{prefix}*-*"):
        try:
            os.kill(int(folder.name[len(prefix):].split("-")[0]), 0)
        except ValueError:
            continue
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
        except PermissionError:
            continue            # alive, another user's


def _remove_old_extractions(fmu_dir: Path):
    """After a build: remove the extractions of FMU files no longer in ``fmu_dir`` (a
    live process may still use those of the current files, which are kept) and the
    unfinished ones of dead processes."""
    root = fmu_dir / EXTRACTED
    current = {_extraction_name(fmu_dir / f"{name}.fmu") for name in fmu_build.FMUS
               if (fmu_dir / f"{name}.fmu").is_file()}
    for folder in root.iterdir():
        if not folder.name.startswith(PART_PREFIX) and folder.name not in current:
            shutil.rmtree(folder, ignore_errors=True)
    remove_dead_process_folders(root, PART_PREFIX)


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
    default = not fmu_dir
    fmu_dir = Path(fmu_dir) if fmu_dir else fmu_cache_dir()
    if not _missing(fmu_dir):
        if default:         # a cache made before the persistent extractions gets them
            try:
                (fmu_dir / EXTRACTED).mkdir(exist_ok=True)
            except PermissionError:
                pass        # a read-only cache: its FMUs are extracted per process
        return fmu_dir
    (fmu_dir / EXTRACTED).mkdir(parents=True, exist_ok=True)
    with _build_lock(fmu_dir):
        for name in _missing(fmu_dir):      # again: another process may have built them
            fmu_build.build_one(name, fmu_dir)
        _remove_old_extractions(fmu_dir)
    return fmu_dir


def build_fmus(out_dir=None) -> list[Path]:
    """Build every FMU into ``out_dir`` (default: the cache the runs use); the paths."""
    out = Path(out_dir) if out_dir else fmu_cache_dir()
    (out / EXTRACTED).mkdir(parents=True, exist_ok=True)
    with _build_lock(out):
        built = fmu_build.build_all(out)
        _remove_old_extractions(out)
        return built
