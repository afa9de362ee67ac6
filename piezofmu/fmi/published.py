"""Real outputs published into the status shim, which answers fmi2GetReal from them.

Every fmi2GetReal through pythonfmu crosses its C++ wrapper and this slave's Python. The
FMU's Linux binary (``fmu_sources/shim/status_shim.c``) keeps a table per instance: the
value of each Real output by slot, a validity byte per slot and a ``servable`` switch. It
answers a read of valid outputs alone, while servable, itself (fmi2OK and the values);
anything else (an invalid or unknown reference, a state that refuses reads) goes to the
slave as before. The slave publishes into the table wherever its outputs change and
marks valid exactly the outputs its own fmi2GetReal would return unchanged, with nothing
logged (``FmiSlave.share_outputs``): a lazily published output (``lazy_outputs``) stays
invalid until the slave has published it.

The slave finds its shim at ``binaries/linux64/<model>.so`` beside its resources folder,
only if the host has already loaded it (RTLD_NOLOAD), and asks it for this instance's table
while the shim's fmi2Instantiate or fmi2Reset runs. Without the shim (another platform,
pythonfmu's own binary, a slave made in Python) ``NoTable`` stands in and the slave serves
every read, as before.
"""
import ctypes
import functools
import operator
import os
import struct
import sys
from pathlib import Path


class _Table(ctypes.Structure):
    """PublishedReals of status_shim.c (same layout)."""

    _fields_ = [("servable", ctypes.c_int), ("references", ctypes.c_uint),
                ("slots", ctypes.c_uint), ("slot", ctypes.POINTER(ctypes.c_int)),
                ("values", ctypes.POINTER(ctypes.c_double)),
                ("valid", ctypes.POINTER(ctypes.c_ubyte))]


class NoTable:
    """No shim: nothing is published, the slave serves every read."""

    names = ()

    def packer(self, names):
        return _ignore

    def marker(self, names):
        return _ignore

    def publish(self, values, lazy=()):
        pass

    def withhold(self):
        pass

    def saved(self):
        return None

    def restore(self, saved):
        pass


def _ignore(*values):
    pass


class PublishedTable:
    """The shim's table of one instance: ``outputs`` ({value reference: name}) in slots,
    the names ``first`` (those among the outputs, in that order) first, so that a slave
    packs what it computes together into consecutive slots at once (``packer``)."""

    def __init__(self, table: _Table, outputs: dict, first=()):
        self.table = table
        self.names = tuple(n for n in first if n in outputs.values()) + tuple(
            n for n in outputs.values() if n not in first)
        self.slot = {name: slot for slot, name in enumerate(self.names)}
        for vr, name in outputs.items():
            table.slot[vr] = self.slot[name]
        n = len(self.names)
        # the values (n doubles) and their validity bytes, adjacent in the shim's memory
        self._memory = memoryview((ctypes.c_char * (9 * n)).from_address(
            ctypes.addressof(table.values.contents))).cast("B")
        self._values, self._valid = self._memory[:8 * n], self._memory[8 * n:]
        self._pack = struct.Struct(f"={n}d").pack_into
        # a tuple of the values (itemgetter of one name gives the value alone)
        first = self.names[0]
        self._get = (operator.itemgetter(*self.names) if n > 1
                     else lambda values: (values[first],))
        self._patterns = {}      # lazy names -> validity bytes

    def _span(self, names) -> slice:
        """The slots of ``names``, which must be consecutive, in order."""
        start = self.slot[names[0]]
        if [self.slot[name] for name in names] != list(range(start, start + len(names))):
            raise ValueError(f"outputs {names} are not in consecutive slots")
        return slice(start, start + len(names))

    def packer(self, names):
        """A function of the values of ``names`` (consecutive slots) that writes them into
        the table (their validity unchanged)."""
        span = self._span(names)
        return functools.partial(struct.Struct(f"={len(names)}d").pack_into, self._values,
                                 8 * span.start)

    def marker(self, names):
        """A function of a bool that marks the outputs ``names`` (consecutive slots) valid
        or not."""
        span, valid = self._span(names), self._valid
        on, off = b"\1" * len(names), b"\0" * len(names)

        def mark(flag: bool):
            valid[span] = on if flag else off
        return mark

    def publish(self, values: dict, lazy=()):
        """The outputs in ``values`` into the table, valid but for the names ``lazy``, and
        the table servable."""
        pattern = self._patterns.get(lazy)
        if pattern is None:
            pattern = self._patterns[lazy] = bytes(name not in lazy for name in self.names)
        self._pack(self._values, 0, *self._get(values))
        self._valid[:] = pattern
        self.table.servable = 1

    def withhold(self):
        """Every read goes to the slave until the next ``publish``."""
        self.table.servable = 0

    def saved(self):
        """The values and their validity now, None if withheld (a saved FMU state keeps
        them)."""
        return bytes(self._memory) if self.table.servable else None

    def restore(self, saved):
        """Back to ``saved``, what ``saved()`` gave in the state the slave restores."""
        if saved is None:
            self.table.servable = 0
        else:
            self._memory[:] = saved
            self.table.servable = 1


_tables = {}        # (resources folder, slave class name) -> the shim's
                    # piezofmu_published_reals, or None


def published_table(slave, declared: dict, first=()):
    """The shim's table for ``slave`` (its Real outputs among ``declared``, {value
    reference: Var}; ``first``: see ``PublishedTable``), or ``NoTable()`` without a shim
    (module doc)."""
    resources = getattr(slave, "resources", None)
    if not resources or not sys.platform.startswith("linux"):
        return NoTable()
    key = (resources, type(slave).__name__)
    if key not in _tables:
        path = str(Path(resources).parent / "binaries" / "linux64" / f"{key[1]}.so")
        try:
            function = ctypes.CDLL(path, mode=os.RTLD_NOW | os.RTLD_NOLOAD).piezofmu_published_reals
        except (OSError, AttributeError):       # not loaded by the host, or no such shim
            function = None
        else:
            function.restype = ctypes.POINTER(_Table)
            function.argtypes = (ctypes.c_uint, ctypes.c_uint)
        _tables[key] = function
    function = _tables[key]
    outputs = {vr: var.name for vr, var in declared.items()
               if var.kind == "Real" and var.causality == "output"}
    table = function(len(declared), len(outputs)) if function is not None and outputs else None
    return PublishedTable(table.contents, outputs, first) if table else NoTable()
