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

The slave asks its shim (``shim.py``) for this instance's table while the shim's
fmi2Instantiate or fmi2Reset runs. Without the shim ``NoTable`` stands in and the slave
serves every read, as before.
"""
import ctypes
import functools
import operator
import struct

from .shim import shim_library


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


class Slots:
    """Where the Real outputs of ``declared`` ({value reference: Var}) go in the shim's
    table: the names ``first`` (those among the outputs, in that order) first, so that a
    slave packs what it computes together into consecutive slots at once (``packer``).
    Made once per variables list and ``first`` (``slave_support.Layout.slots``) and shared
    by the instances of their slaves. Read-only."""

    def __init__(self, declared: dict, first=()):
        outputs = {vr: var.name for vr, var in declared.items()
                   if var.kind == "Real" and var.causality == "output"}
        self.references = len(declared)
        self.names = tuple(n for n in first if n in outputs.values()) + tuple(
            n for n in outputs.values() if n not in first)
        self.slot = {name: slot for slot, name in enumerate(self.names)}
        n = len(self.names)
        #: the table's slot of each value reference (-1: not published), as its C ints
        self.slot_bytes = bytes((ctypes.c_int * self.references)(
            *(self.slot[outputs[vr]] if vr in outputs else -1
              for vr in range(self.references))))
        self.pack = struct.Struct(f"={n}d").pack_into
        # a tuple of the values (itemgetter of one name gives the value alone)
        only = self.names[0] if n else None
        self.get = (operator.itemgetter(*self.names) if n > 1
                    else lambda values: (values[only],))
        self._patterns = {}      # lazy names -> validity bytes
        self._packs = {}         # names -> (their first slot, pack_into of their values)

    def pattern(self, lazy) -> bytes:
        """The validity bytes of the outputs, valid but for the names ``lazy``."""
        pattern = self._patterns.get(lazy)
        if pattern is None:
            pattern = self._patterns[lazy] = bytes(name not in lazy for name in self.names)
        return pattern

    def span(self, names) -> slice:
        """The slots of ``names``, which must be consecutive, in order."""
        start = self.slot[names[0]]
        if [self.slot[name] for name in names] != list(range(start, start + len(names))):
            raise ValueError(f"outputs {names} are not in consecutive slots")
        return slice(start, start + len(names))

    def packing(self, names) -> tuple:
        """(first slot, ``pack_into`` of the values) of ``names`` (consecutive slots)."""
        found = self._packs.get(names)
        if found is None:
            found = self._packs[names] = (self.span(names).start, struct.Struct(
                f"={len(names)}d").pack_into)
        return found


class PublishedTable:
    """The shim's table of one instance, laid out by ``slots`` (``Slots``)."""

    def __init__(self, table: _Table, slots: Slots):
        self.table, self.slots = table, slots
        self.names, self.slot = slots.names, slots.slot
        ctypes.memmove(table.slot, slots.slot_bytes, len(slots.slot_bytes))
        n = len(self.names)
        # the values (n doubles) and their validity bytes, adjacent in the shim's memory
        self._memory = memoryview((ctypes.c_char * (9 * n)).from_address(
            ctypes.addressof(table.values.contents))).cast("B")
        self._values, self._valid = self._memory[:8 * n], self._memory[8 * n:]
        self._pack, self._get, self._pattern = slots.pack, slots.get, slots.pattern

    def packer(self, names):
        """A function of the values of ``names`` (consecutive slots) that writes them into
        the table (their validity unchanged)."""
        start, pack = self.slots.packing(tuple(names))
        return functools.partial(pack, self._values, 8 * start)

    def marker(self, names):
        """A function of a bool that marks the outputs ``names`` (consecutive slots) valid
        or not."""
        span, valid = self.slots.span(names), self._valid
        on, off = b"\1" * len(names), b"\0" * len(names)

        def mark(flag: bool):
            valid[span] = on if flag else off
        return mark

    def publish(self, values: dict, lazy=()):
        """The outputs in ``values`` into the table, valid but for the names ``lazy``, and
        the table servable."""
        self._pack(self._values, 0, *self._get(values))
        self._valid[:] = self._pattern(lazy)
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


def published_table(slave, slots: Slots):
    """The shim's table for ``slave``, laid out by ``slots``, or ``NoTable()`` without a
    shim (module doc)."""
    library = shim_library(slave)
    function = getattr(library, "piezofmu_published_reals", None) if library else None
    if function is None or not slots.names:
        return NoTable()
    function.restype = ctypes.POINTER(_Table)
    function.argtypes = (ctypes.c_uint, ctypes.c_uint)
    table = function(slots.references, len(slots.names))
    return PublishedTable(table.contents, slots) if table else NoTable()
