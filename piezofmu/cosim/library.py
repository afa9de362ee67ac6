"""FMU files loaded once per process: their extraction, model description and fmpy
``FMU2Slave`` (the loaded library and its typed FMI functions), shared by every
``instance.FmuInstance`` of the file.

pythonfmu's library must never be unloaded (it holds Python objects; reloading it after
dlclose crashes), so instances share one extracted copy and its loaded library. The
folders are removed when the process exits (normally or by an exception); those of a
process that was killed are removed by the next one that extracts.
"""
import atexit
import copy
import os
import shutil
import tempfile
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

_extracted: dict = {}
_descriptions: dict = {}      # (path, mtime, size) -> fmpy ModelDescription (read-only)
_slaves: dict = {}            # (extraction, model identifier) -> fmpy FMU2Slave, never
                              # instantiated: the loaded library and its ctypes functions
_PREFIX = "piezofmu-fmu-"       # + pid: the extraction folders of one process


def _unzipped(path: Path) -> str:
    """The folder of this process's one extraction of the FMU file (see the module doc)."""
    key = (str(path.resolve()), path.stat().st_mtime_ns)
    if key not in _extracted:
        if not _extracted:
            _remove_stale_extractions()
            atexit.register(remove_extractions)
        folder = tempfile.mkdtemp(prefix=f"{_PREFIX}{os.getpid()}-")
        try:
            _extracted[key] = extract(str(path), unzipdir=folder)
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise
    return _extracted[key]


def _description(path: Path):
    """The FMU's model description, parsed once per file version and process."""
    stat = path.stat()
    key = (str(path.resolve()), stat.st_mtime_ns, stat.st_size)
    if key not in _descriptions:
        _descriptions[key] = read_model_description(str(path))
    return _descriptions[key]


def _slave(description, unzipdir: str, instance_name: str) -> FMU2Slave:
    """An fmpy FMU2Slave for one instance: a copy of one per extracted FMU and process, so
    that the library is loaded and its functions typed once (fmpy inspects the signature
    of every FMI function for each FMU2Slave: ~0.9 ms); a copy shares the library and the
    functions and has its own instance name, component and callbacks."""
    identifier = description.coSimulation.modelIdentifier
    key = (unzipdir, identifier)
    if key not in _slaves:
        _slaves[key] = FMU2Slave(guid=description.guid, unzipDirectory=unzipdir,
                                 modelIdentifier=identifier)
    slave = copy.copy(_slaves[key])
    slave.instanceName, slave.component, slave.callbacks = instance_name, None, None
    return slave


def loaded_fmus() -> int:
    """How many FMU files this process has extracted and loaded (never unloaded)."""
    return len(_extracted)


def remove_extractions():
    """Remove this process's FMU extraction folders (at exit; a forked sweep worker calls
    it itself)."""
    for folder in _extracted.values():
        shutil.rmtree(folder, ignore_errors=True)


def _remove_stale_extractions():
    """Remove the extraction folders of processes that no longer run."""
    for folder in Path(tempfile.gettempdir()).glob(f"{_PREFIX}*-*"):
        try:
            pid = int(folder.name[len(_PREFIX):].split("-")[0])
            os.kill(pid, 0)
        except ValueError:
            continue
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
        except PermissionError:
            continue            # alive, another user's
