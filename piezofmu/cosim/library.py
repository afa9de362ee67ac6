"""FMU files loaded once per process: their extraction, model description and fmpy
``FMU2Slave`` (the loaded library and its typed FMI functions), shared by every
``instance.FmuInstance`` of the file.

pythonfmu's library must never be unloaded (it holds Python objects; reloading it after
dlclose crashes), so instances share one extracted copy and its loaded library.

An FMU in a folder the cache manages (``packaging.cache.persistent_extraction``) is
extracted once per file content, for every process: unzipped into a ``.part-<pid>-``
folder beside the final one, its bundled Python sources compiled there (pythonfmu imports
them from ``resources/``, so their ``__pycache__`` comes with it), then renamed into place;
a process that loses the race uses the winner's folder, which nobody modifies after. This
saves each process (a sweep worker, a CLI run) the unzip and the compilation. Any other
FMU file (a user's own path, or a read-only cache) is extracted per process into a
temporary folder, removed when the process exits (normally or by an exception); those of
a process that was killed are removed by the next one that extracts.
"""
import atexit
import copy
import os
import shutil
import tempfile
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from ..packaging.cache import PART_PREFIX, persistent_extraction, remove_dead_process_folders
from ..packaging.versions import file_digest

_extracted: dict = {}         # (absolute path, content digest) -> its extraction's folder
_temporary: list = []         # this process's own extraction folders (removed at exit)
_descriptions: dict = {}      # content digest -> ``_description``'s triple, read-only:
                              # shared by the file's instances
_slaves: dict = {}            # (extraction, model identifier) -> fmpy FMU2Slave, never
                              # instantiated: the loaded library and its ctypes functions
_PREFIX = "piezofmu-fmu-"       # + pid: the extraction folders of one process


def _unzipped(path: Path) -> str:
    """The folder of this process's one extraction of the FMU file (see the module doc):
    an absolute path (fmpy makes a file URI of it, and the working directory may change).
    A new content of the file (``packaging.versions``) gets its own extraction."""
    path = Path(os.path.abspath(path))
    key = (str(path), file_digest(path))
    if key not in _extracted:
        final = persistent_extraction(path)
        _extracted[key] = _published(path, final) if final else _temporary_extraction(path)
    return _extracted[key]


def _published(path: Path, final: Path) -> str:
    """The FMU's persistent extraction ``final``, made atomically if it is not there."""
    if final.is_dir():
        return str(final)
    import compileall      # here: only the first process of a build compiles
    remove_dead_process_folders(final.parent, PART_PREFIX)
    try:
        part = tempfile.mkdtemp(prefix=f"{PART_PREFIX}{os.getpid()}-", dir=final.parent)
    except PermissionError:     # a read-only cache (shared install): extract per process
        return _temporary_extraction(path)
    try:
        extract(str(path), unzipdir=part)
        compileall.compile_dir(os.path.join(part, "resources"), quiet=2)
        os.rename(part, final)
    except OSError:
        if not final.is_dir():      # else another process renamed its copy first: use it
            raise
    finally:
        shutil.rmtree(part, ignore_errors=True)
    return str(final)


def _temporary_extraction(path: Path) -> str:
    """A per-process extraction of an FMU outside the cache (see the module doc)."""
    if not _temporary:
        remove_dead_process_folders(Path(tempfile.gettempdir()), _PREFIX)
        atexit.register(remove_extractions)
    folder = tempfile.mkdtemp(prefix=f"{_PREFIX}{os.getpid()}-")
    _temporary.append(folder)
    try:
        return extract(str(path), unzipdir=folder)
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise


def _description(path: Path) -> tuple:
    """(model description, {name: model variable}, the inputs no output depends on) of
    the FMU, made once per file content and process."""
    key = file_digest(path)
    if key not in _descriptions:
        description = read_model_description(str(path))
        _descriptions[key] = (description, {v.name: v for v in description.modelVariables},
                              _inert_inputs(description))
    return _descriptions[key]


def _inert_inputs(description) -> frozenset:
    """Names of the inputs that no output depends on (the model structure's dependencies;
    an output without them depends on every input), so setting them leaves the outputs."""
    inputs = {v.name for v in description.modelVariables if v.causality == "input"}
    for unknown in description.outputs:
        if unknown.dependencies is None:
            return frozenset()
        inputs.difference_update(variable.name for variable in unknown.dependencies)
    return frozenset(inputs)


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
    """Remove this process's temporary FMU extraction folders (at exit; a forked sweep
    worker calls it itself); the persistent ones stay for the next process."""
    for folder in _temporary:
        shutil.rmtree(folder, ignore_errors=True)
