"""The life of a run's output folder.

``RunFolder(out_dir)`` (a context manager) makes the folder one run's own:

* it takes an exclusive lock (``FolderLock``: ``.piezofmu.lock``, POSIX ``fcntl.flock``,
  released by the OS when the process dies) and refuses a folder held by a running process,
  naming its pid (sweeps lock their folder the same way);
* it removes every file an older run wrote there (``OUTPUT_FILES`` and the files that run's
  summary lists), so no old file is left beside the new ones;
* it writes ``summary.json`` with ``"complete": false`` when the run starts (``start``); the
  run rewrites it at its end (``write_json``: strict JSON, temporary file and rename). A
  folder whose summary says ``complete: false`` holds a run that was killed, failed or is
  still running.

The signals of a run (stopping it, the CLI's handler) are ``run.signals``.
"""
import json
import math
import os
from pathlib import Path

from .config import ConfigError

try:
    import fcntl
except ImportError:     # Windows: no lock (documented in the README as untested)
    fcntl = None

LOCK_NAME = ".piezofmu.lock"
#: every file a run writes into its folder (run/export.py writes them; summary.json lists
#: them): a new run removes them all (``RunFolder.remove_older_run``)
OUTPUT_FILES = ("timeseries.csv", "impacts.csv", "phases.csv", "windows.csv", "units.json",
                "results.h5", "summary.json")


def finite_json(value):
    """``value`` with every non-finite float replaced by None (valid, strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_json(v) for v in value]
    return value


def write_json(path: Path, data: dict):
    """Strict JSON (no NaN), written to a temporary file and renamed over ``path``."""
    path = Path(path)
    part = path.with_name(f".{path.name}.{os.getpid()}.part")
    part.write_text(json.dumps(finite_json(data), indent=2, allow_nan=False) + "\n")
    os.replace(part, path)


def prepare_folder(out_dir, option: str = "--out") -> Path:
    """Create ``out_dir`` (ConfigError naming ``option`` if it is a file or unwritable)."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{option} {out} is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test.{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as error:
        raise ConfigError(f"{option} {out}: cannot write there ({error.strerror or error})") \
            from None
    return out


class FolderLock:
    """Exclusive use of a folder by this process (a run's or a sweep's): ConfigError
    naming the holder's pid when a running process has it."""

    def __init__(self, folder):
        self.out = Path(folder)
        self._lock = None

    def __enter__(self):
        self._acquire()
        return self

    def __exit__(self, *exc):
        self._release()
        return False

    def _acquire(self):
        if fcntl is None:
            return
        handle = open(self.out / LOCK_NAME, "a+")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.seek(0)
            holder = handle.read().strip() or "unknown"
            handle.close()
            raise ConfigError(f"--out {self.out} is in use by a running piezofmu process "
                              f"(pid {holder}): wait for it, or choose another folder") \
                from None
        handle.seek(0)
        handle.truncate()
        handle.write(f"{os.getpid()}\n")
        handle.flush()
        self._lock = handle

    def _release(self):
        if self._lock is not None:
            self._lock.close()       # closing drops the flock
            self._lock = None


class RunFolder(FolderLock):
    """One run's output folder (``out_dir`` None: no files, nothing to do): locked on
    entry; ``remove_older_run`` and ``start`` (the start summary) at a new run's start."""

    def __init__(self, out_dir, header: dict | None = None):
        super().__init__(out_dir if out_dir is not None else ".")
        self.out = None if out_dir is None else Path(out_dir)
        self.header = dict(header or {})

    def __enter__(self):
        if self.out is not None:
            prepare_folder(self.out)
            self._acquire()
        return self

    def start(self):
        """At the start of the run: summary.json says ``"complete": false``."""
        if self.out is not None:
            write_json(self.out / "summary.json", {"complete": False, **self.header})

    def remove_older_run(self):
        """Remove the files of an older run: ``OUTPUT_FILES`` and those its summary lists."""
        if self.out is None:
            return
        names = set(OUTPUT_FILES)
        try:
            listed = json.loads((self.out / "summary.json").read_text()).get("files", [])
            names.update(n for n in listed if isinstance(n, str) and Path(n).name == n)
        except (OSError, ValueError, AttributeError):
            pass
        for name in names:
            path = self.out / name
            if path.is_file() or path.is_symlink():
                path.unlink()
