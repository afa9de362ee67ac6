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

Every process that uses a folder of the default cache (by default, or by its path, as
sweep workers and Dask workers on the same host do) holds a shared lock on its
``.in-use.lock`` for its life (``_hold``, taken by ``use_folder``; forked workers share
their parent's). A build into the cache removes
the folders of other source hashes (older builds, ~7 MB each) whose in-use and build locks
it can take exclusively, that is, that no running process uses (``_remove_superseded``).
A folder with no ``.in-use.lock`` was only used by versions before these locks and is
kept: such a process may still run from it. A process never removes a folder it holds
itself (on NFS flock is per process, so its own lock would not stop it, and reopening the
lock file would drop its hold).
"""
import io
import os
import re
import shutil
import zipfile
import zlib
from contextlib import contextmanager
from pathlib import Path

from . import build as fmu_build
from .versions import file_content, file_digest, known_digest

try:
    import fcntl
except ImportError:     # Windows: builds are not locked (documented as untested)
    fcntl = None


EXTRACTED = ".extracted"
PART_PREFIX = ".part-"      # + pid: an extraction being made (renamed when whole)
BUILD_LOCK = ".build.lock"  # exclusive while a process builds into the folder
IN_USE = ".in-use.lock"     # shared by every process that uses the cache folder (_hold)
_REMOVING = ".removing-"    # + pid + hash: a superseded cache folder being deleted
_SOURCE_HASH = re.compile(r"[0-9a-f]{12}")      # a cache folder's name (build.source_hash)
_held: dict = {}            # cache folder -> its open in-use lock file, for this process


def fmu_cache_dir() -> Path:
    """Where built FMUs are kept: $PIEZOFMU_FMU_DIR, else a per-source-hash user cache."""
    if os.environ.get("PIEZOFMU_FMU_DIR"):
        return Path(os.environ["PIEZOFMU_FMU_DIR"])
    return _cache_root() / fmu_build.source_hash()


def _cache_root() -> Path:
    """The per-source-hash cache's folder (its folders are the builds of each hash)."""
    base = os.environ.get("XDG_CACHE_HOME")        # (the home folder only if unset)
    base = Path(base) if base is not None else Path.home() / ".cache"
    return base / "piezofmu" / "fmus"


_verified: set = set()      # digests of the FMU files found whole in this process (a
                            # check costs ~5 ms per FMU; a digest is kept per file version)


def fmu_is_usable(path: Path) -> bool:
    """Is ``path`` a whole FMU archive (every member's CRC right, a model description)?
    The bytes checked are the bytes hashed: read and hashed once."""
    try:
        if known_digest(path) in _verified:
            return True
        content, digest = file_content(path)
        if digest in _verified:
            return True
        with zipfile.ZipFile(io.BytesIO(content)) as archive:
            whole = ("modelDescription.xml" in archive.namelist()
                     and archive.testzip() is None)
    except (OSError, zipfile.BadZipFile, EOFError, ValueError, zlib.error):
        return False
    if whole:
        _verified.add(digest)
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
    with open(fmu_dir / BUILD_LOCK, "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _missing(fmu_dir: Path) -> list[str]:
    return [name for name in fmu_build.FMUS if not fmu_is_usable(fmu_dir / f"{name}.fmu")]


def _hold(folder: Path):
    """Take the shared in-use lock of the cache folder ``folder`` (made if missing, with
    ``.extracted/``) for the rest of this process (its forked children share it): a build
    of other sources removes only folders that nobody holds (``_remove_superseded``)."""
    while True:
        try:
            (folder / EXTRACTED).mkdir(parents=True, exist_ok=True)
            handle = open(folder / IN_USE, "a")
        except FileNotFoundError:      # removed between the two: make it again
            continue
        except OSError:                # a read-only cache (no permission, a read-only
            _held[folder] = None       # mount): its FMUs are extracted per process, and
            return                     # this process cannot remove it
        if fcntl is not None:
            fcntl.flock(handle, fcntl.LOCK_SH)     # waits while a remover holds it
            try:
                held = os.fstat(handle.fileno()).st_ino == os.stat(folder / IN_USE).st_ino
            except FileNotFoundError:
                held = False
            if not held:                # removed while this process waited: make it again
                handle.close()
                continue
        _held[folder] = handle
        return


def _in_cache(folder: Path) -> bool:
    """Is ``folder`` one of the per-source-hash cache's folders (which a build of other
    sources removes unless a process holds it), whatever $PIEZOFMU_FMU_DIR says?"""
    try:
        return folder.resolve().parent == _cache_root().resolve()
    except OSError:
        return False


def _remove_superseded(current: Path):
    """After a build into the per-source-hash cache: remove the folders of other sources'
    builds (~7 MB each) that no process holds (``_hold``; a builder holds it too), and what
    a killed remover left."""
    if fcntl is None or os.environ.get("PIEZOFMU_FMU_DIR"):
        return
    mine = {Path(folder).resolve() for folder, handle in _held.items() if handle}
    for folder in current.parent.iterdir():
        if folder.name.startswith(_REMOVING):
            shutil.rmtree(folder, ignore_errors=True)
        elif folder != current and _SOURCE_HASH.fullmatch(folder.name) and folder.is_dir() \
                and folder.resolve() not in mine:
            _remove_unused(folder)


def _remove_unused(folder: Path):
    """Remove ``folder`` unless a process holds its in-use or build lock: renamed away
    while both are held exclusively (a process that waits to hold it sees it gone and
    makes a new one), then deleted."""
    try:    # a folder without an in-use lock file was never held: it may be used by a
            # process of a version before the locks, so it is kept
        with open(folder / IN_USE, "r+") as in_use, open(folder / BUILD_LOCK, "a") as build:
            for handle in (in_use, build):
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            doomed = folder.with_name(f"{_REMOVING}{os.getpid()}-{folder.name}")
            os.rename(folder, doomed)
    except OSError:         # held (BlockingIOError), or removed by another process
        return
    shutil.rmtree(doomed, ignore_errors=True)


def use_folder(fmu_dir: Path | None = None) -> Path:
    """The FMU folder ``fmu_dir`` (default: the cache's), held in use by this process for
    its life where it is a folder of the per-source-hash cache (``_hold``), so that no
    build of other sources removes it; nothing is built."""
    fmu_dir = Path(fmu_dir) if fmu_dir else fmu_cache_dir()
    if fmu_dir not in _held:
        if _in_cache(fmu_dir):  # by default, or by its path: a sweep's or Dask's workers
            _hold(fmu_dir)  # a cache made before the persistent extractions gets them too
        else:           # outside the per-source-hash cache (the user's): never removed
            _held[fmu_dir] = None
    return fmu_dir


def ensure_fmus(fmu_dir: Path | None = None) -> Path:
    """Build the FMUs into ``fmu_dir`` (default: the cache, held in use by this process)
    unless they are there, whole."""
    folder = use_folder(fmu_dir)
    if _missing(folder):
        def build_missing(out):
            for name in _missing(out):      # again: another process may have built them
                fmu_build.build_one(name, out)
        _build_into(folder, build_missing, default=not fmu_dir)
    return folder


def build_fmus(out_dir=None) -> list[Path]:
    """Build every FMU into ``out_dir`` (default: the cache the runs use); the paths."""
    return _build_into(use_folder(out_dir), fmu_build.build_all, default=not out_dir)


def _build_into(folder: Path, build, default: bool):
    """``build(folder)`` under the folder's build lock, then the extractions of files no
    longer there removed and, in the default cache, the older builds nobody holds."""
    (folder / EXTRACTED).mkdir(parents=True, exist_ok=True)
    with _build_lock(folder):
        built = build(folder)
        _remove_old_extractions(folder)
        if default:
            _remove_superseded(folder)
        return built
