"""The slave's side of the status shim (``fmu_sources/shim/status_shim.c``), the FMU's
Linux binary over pythonfmu's library.

The slave finds its shim at ``binaries/linux64/<model>.so`` beside its resources folder,
only if the host has already loaded it (RTLD_NOLOAD), and calls it while the shim's
fmi2Instantiate or fmi2Reset runs (the slave's constructor runs inside them):
  * ``piezofmu_published_reals``: the table of Real outputs the shim serves to fmi2GetReal
    (``published.py``);
  * ``piezofmu_direct_calls``: the slave and its log queue, so that the shim makes
    fmi2DoStep, fmi2GetFMUstate, fmi2SetFMUstate and fmi2FreeFMUstate itself (the slave's
    ``do_step``, ``_get_fmu_state``, ``_set_fmu_state`` called by name, the GIL held, the
    queued messages delivered), exactly as pythonfmu's library would, without its per-call
    C++ work.
Without the shim (another platform, pythonfmu's own binary, a slave made in Python) there
is no table and every call goes through pythonfmu, as before.
"""
import ctypes
import os
import sys
from pathlib import Path

_libraries = {}     # (resources folder, slave class) -> the loaded shim (ctypes.PyDLL), or None


def shim_library(slave):
    """The loaded shim of ``slave``'s FMU (a ``ctypes.PyDLL``: calls keep the GIL), or None
    (module doc)."""
    resources = getattr(slave, "resources", None)
    if not resources or not sys.platform.startswith("linux"):
        return None
    key = (resources, type(slave).__name__)     # no path built per instance
    if key not in _libraries:
        path = Path(resources).parent / "binaries" / "linux64" / f"{key[1]}.so"
        try:
            library = ctypes.PyDLL(str(path), mode=os.RTLD_NOW | os.RTLD_NOLOAD)
        except OSError:                 # not loaded by the host
            library = None
        _libraries[key] = library
    return _libraries[key]


def register_direct_calls(slave) -> bool:
    """Register ``slave`` with its shim for the direct calls (module doc); False where
    there is no shim that has them (the calls then go through pythonfmu's library)."""
    library = shim_library(slave)
    register = getattr(library, "piezofmu_direct_calls", None) if library else None
    queue = slave._get_log_queue()      # the list pythonfmu's library reads the messages of
    if register is None or type(queue) is not list:
        return False
    register.restype, register.argtypes = ctypes.c_int, (ctypes.py_object, ctypes.py_object)
    return register(slave, queue) == 1
