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

from ..physics.terms import term_count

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


# --- the fixed-order products and the armed repeated step ---------------------------------
class _LtiCall(ctypes.Structure):
    """LtiCall of status_shim.c (same layout: ``_layouts_match``)."""

    _fields_ = [("n", ctypes.c_int), ("forms", ctypes.c_int), ("phi", ctypes.c_void_p),
                ("grams", ctypes.c_void_p), ("y", ctypes.c_void_p), ("y1", ctypes.c_void_p),
                ("increments", ctypes.c_void_p)]


class Term(ctypes.Structure):
    """Term of status_shim.c: (op, i, j, c) of ``physics/terms.py``."""

    _fields_ = [("op", ctypes.c_int), ("i", ctypes.c_int), ("j", ctypes.c_int),
                ("c", ctypes.c_double)]


#: status_shim.c's ARMED_MAX_N, ARMED_MAX_FORMS, ARMED_MAX_ENTRIES, ARMED_MAX_TERMS
MAX_N, MAX_FORMS, MAX_ENTRIES, MAX_TERMS = 16, 4, 16, 48


class Armed(ctypes.Structure):
    """Armed of status_shim.c (same layout: ``_layouts_match``)."""

    _fields_ = [("armed", ctypes.c_int), ("stepped", ctypes.c_int), ("n", ctypes.c_int),
                ("forms", ctypes.c_int), ("force_index", ctypes.c_int),
                ("generator_index", ctypes.c_int), ("entries", ctypes.c_int),
                ("outputs", ctypes.c_int), ("h", ctypes.c_double), ("time", ctypes.c_double),
                ("force", ctypes.c_double), ("omega", ctypes.c_double),
                ("phi", ctypes.c_void_p), ("grams", ctypes.c_void_p),
                ("y", ctypes.c_double * MAX_N), ("ledger", ctypes.c_double * MAX_FORMS),
                ("generator", Term * 2), ("motion", Term * 2),
                ("entry_terms", ctypes.c_int * MAX_ENTRIES), ("terms", Term * MAX_TERMS),
                ("output_entry", ctypes.c_int * MAX_ENTRIES),
                ("output_slot", ctypes.c_int * MAX_ENTRIES),
                ("ledger_slot", ctypes.c_int * MAX_FORMS), ("force_vr", ctypes.c_int)]


def _shim_function(slave, name: str):
    """The shim's exported ``name`` (ctypes), or None without a shim that has it or whose
    LtiCall, Term and Armed have other sizes than these declarations."""
    library = shim_library(slave)
    layouts = getattr(library, "piezofmu_layouts", None) if library else None
    if layouts is None:
        return None
    layouts.restype = ctypes.c_int
    layouts.argtypes = (ctypes.c_size_t,) * 3
    if layouts(ctypes.sizeof(_LtiCall), ctypes.sizeof(Term), ctypes.sizeof(Armed)) != 1:
        return None
    return getattr(library, name, None)


def armed_step(slave):
    """The shim's Armed struct of ``slave``'s instance (ctypes), or None without a shim
    that has it (call while the shim's fmi2Instantiate or fmi2Reset runs)."""
    function = _shim_function(slave, "piezofmu_armed_step")
    if function is None:
        return None
    function.restype = ctypes.POINTER(Armed)
    pointer = function()
    return pointer.contents if pointer else None


def fits(n: int, forms: int, sums, outputs: int) -> bool:
    """Whether a model of state size n, ``forms`` quadratic forms, the table ``sums``
    (``physics/terms.py``) and ``outputs`` published values fits the shim's fixed sizes
    (one that does not is never armed; its steps are the slave's)."""
    return (n <= MAX_N and forms <= MAX_FORMS and len(sums) <= MAX_ENTRIES
            and term_count(sums) <= MAX_TERMS and outputs <= MAX_ENTRIES)


def fixed_order_products(slave, n: int, forms: int):
    """``products(entry, y, phi, grams) -> (Phi y or None, [increments] or None)`` by the
    shim's piezofmu_lti_products (every sum left to right: the bits of the shim's armed
    step), or None without a shim that has it or for a model larger than its sizes
    (``fits``). ``entry``: an ExactLTI cache entry [P(h), its Gram rows or None]; ``phi``,
    ``grams``: whether to make Phi y, the increments. P(h) is copied into a buffer of a
    fixed address when it changes (an array's ``ctypes.data`` costs 8 us here, a copy
    0.4 us)."""
    import numpy as np
    function = _shim_function(slave, "piezofmu_lti_products")
    if function is None or n > MAX_N or forms > MAX_FORMS:
        return None
    function.restype, function.argtypes = None, (ctypes.c_void_p,)
    io = np.empty(2 * n + forms + (forms + 1) * n * n)
    y_in, y_out, increments = io[:n], io[n:2 * n], io[2 * n:2 * n + forms]
    stack = io[2 * n + forms:].reshape((forms + 1) * n, n)
    at = io.ctypes.data + 8 * np.array([0, n, 2 * n, 2 * n + forms, 2 * n + forms + n * n])
    y_at, y1_at, increments_at, phi_at, grams_at = at.tolist()
    calls = {(phi, grams): _LtiCall(n, forms, phi_at, grams_at if grams else None, y_at,
                                    y1_at if phi else None, increments_at)
             for phi in (True, False) for grams in (True, False)}
    addresses = {key: ctypes.addressof(call) for key, call in calls.items()}
    last = [None, None]     # the entry's P(h) and Gram rows copied (kept: identity)

    def products(entry, y, phi: bool, grams: bool):
        if entry[0] is not last[0] or entry[1] is not last[1]:   # the Gram rows made later
            stack[...] = last[0] = entry[0]
            last[1] = entry[1]
        y_in[:] = y
        function(addresses[phi, grams])
        return (y_out.copy() if phi else None, increments.tolist() if grams else None)
    products.calls = calls      # kept alive with the closure
    return products
