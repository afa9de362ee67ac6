"""Constant-memory storage of a run: append-only binary tables in ``DIR/spool/``.

Every row, impact, phase and statistics window goes to disk as it is made, in a buffer of
``BUFFER_ROWS`` records; nothing of the record is kept in memory. A table is a file of
fixed-size little-endian records (a numpy structured dtype, described in
``spool/meta.json``): it is read back in chunks with numpy alone, and a resumed run
truncates it to the record count its checkpoint saw. Without a directory the tables live in
memory (short runs from Python). ``export.py`` turns the spool into HDF5 and CSV at the end.
"""
import io
import json
import os
import struct
from pathlib import Path

import numpy as np

from ..cosim.record import IMPACT_COLUMNS

BUFFER_ROWS = 4096
#: row kinds of the timeseries ``event`` column, stored as their index (uint8): append only
EVENTS = ("output", "before_impact", "after_impact", "stick", "release", "engage",
          "disengage", "interrupted")
#: the recorder's impact columns (its order: records are tuples) with their units
IMPACT_FIELDS = tuple(zip(IMPACT_COLUMNS, ("s", "m", "m/s", "m/s", "m/s", "m/s", "N s")))
WINDOW_FIELDS = (("start", "s"), ("end", "s"), ("energy_j", "J"), ("average_power_w", "W"),
                 ("peak_voltage_v", "V"), ("impacts", "1"))
PHASE_FIELDS = (("phase", None), ("start", "s"), ("end", "s"))
SPOOL = "spool"
_OUTPUT = EVENTS.index("output")


class Table:
    """Records of one structured dtype appended to ``path`` (None: kept in memory)."""

    def __init__(self, path, dtype: np.dtype, truncate_to: int | None = None):
        self.path, self.dtype = (Path(path) if path else None), np.dtype(dtype)
        # records not yet written: their bytes, packed as they come (a row's values die
        # with its tuple, and the floats of the next row reuse their memory), or tuples
        # where a field's type has no struct code
        self._pending = []
        self._pack = _packer(self.dtype)
        if self.path is None:
            self._file = io.BytesIO()
            self._written = 0
        else:
            resume = truncate_to is not None
            held = self.path.stat().st_size // self.dtype.itemsize if self.path.exists() else 0
            if resume and held < truncate_to:
                raise ValueError(f"{self.path} holds {held} records, its checkpoint "
                                 f"{truncate_to}: the spool is incomplete")
            self._file = open(self.path, "r+b" if resume and self.path.exists() else "w+b")
            if resume:      # drop what was written after the checkpoint
                self._file.truncate(truncate_to * self.dtype.itemsize)
                self._file.seek(0, os.SEEK_END)
            self._written = truncate_to if resume else 0

    def append(self, values: tuple):
        pending = self._pending
        pending.append(self._pack(*values) if self._pack is not None else values)
        if len(pending) == BUFFER_ROWS:
            self.flush()

    def flush(self, sync: bool = False):
        if self._file.closed:
            return
        if self._pending:
            self._file.write(b"".join(self._pending) if self._pack is not None else
                             np.array(self._pending, self.dtype).tobytes())
            self._written += len(self._pending)
            self._pending = []
        self._file.flush()
        if sync and self.path is not None:
            os.fsync(self._file.fileno())

    def __len__(self) -> int:
        return self._written + len(self._pending)

    def chunks(self, size: int = 1 << 14):
        """The records in order, ``size`` at a time (memory bounded by the chunk)."""
        self.flush()
        if self.path is None:
            records = np.frombuffer(self._file.getvalue(), self.dtype)
            for start in range(0, len(records), size):
                yield records[start:start + size]
            return
        with open(self.path, "rb") as handle:
            for start in range(0, self._written, size):
                yield np.fromfile(handle, self.dtype, min(size, self._written - start))

    def column(self, name: str) -> np.ndarray:
        """One field of every record as a contiguous array, read chunk by chunk."""
        out = np.empty(len(self), self.dtype[name])
        start = 0
        for chunk in self.chunks():
            out[start:start + len(chunk)] = chunk[name]
            start += len(chunk)
        return out

    def close(self):
        self.flush()
        if self.path is not None:
            self._file.close()


_STRUCT_CODES = {"<f8": "d", "<i8": "q", "|u1": "B", "|i1": "b"}  # numpy's dtype.str


def _packer(dtype: np.dtype):
    """``struct`` packing of one record into ``dtype``'s bytes (twice as fast as numpy's
    conversion of tuples), or None where a field has another type."""
    codes = [_STRUCT_CODES.get(dtype[name].str) for name in dtype.names]
    if None in codes:
        return None
    packer = struct.Struct("<" + "".join(codes))
    return packer.pack if packer.size == dtype.itemsize else None


def _dtype(fields) -> np.dtype:
    return np.dtype([(name, "<i8" if name == "impacts" else "<f8") for name, _ in fields])


class RunStore:
    """The tables of a run and the observers that digest rows as they pass.

    ``columns``: (name, numpy dtype, unit) of the timeseries in recording order (``event``
    is stored as its index in EVENTS, ``event_code``). ``keep_rows=False`` keeps statistics
    only (phases, windows, impacts). A row is a tuple in that order (``row(values)``), an
    impact one in IMPACT_FIELDS order. ``observers`` are told the columns once
    (``attach(table, columns)``, their table is ``tables[observer.name]``), then get
    ``row(values)`` and ``impact(values)``; each has ``name``, ``state()`` and
    ``restore(state)`` for checkpoints. ``counts`` (from a checkpoint) truncates existing
    tables to those record counts.
    """
    event_code = {name: i for i, name in enumerate(EVENTS)}

    def __init__(self, directory, columns, keep_rows=True, observers=(), counts=None):
        self.directory = Path(directory) / SPOOL if directory is not None else None
        if self.directory is not None:
            self.directory.mkdir(parents=True, exist_ok=True)
        self.columns = [name for name, _, _ in columns]
        self.units = {name: unit for name, _, unit in columns}
        self.keep_rows = keep_rows
        dtypes = {"timeseries": np.dtype([(n, "<u1" if n == "event" else np.dtype(t).str)
                                          for n, t, _ in columns]),
                  "impacts": _dtype(IMPACT_FIELDS),
                  "phases": np.dtype([("phase", "<u1"), ("start", "<f8"), ("end", "<f8")]),
                  "windows": _dtype(WINDOW_FIELDS)}
        counts = counts or {}
        self.tables = {name: Table(self._path(name), dtype, counts.get(name))
                       for name, dtype in dtypes.items()}
        self._timeseries = self.tables["timeseries"]
        self.observers = list(observers)
        for observer in self.observers:
            observer.attach(self.tables[observer.name], self.columns)
        # what every row goes to, in order
        self._row_sinks = ([self._timeseries.append] if keep_rows else []) + \
            [observer.row for observer in self.observers]
        if self.directory is not None:
            meta = {"format": "piezofmu spool 1", "byte_order": "little",
                    "tables": {name: [list(f) for f in table.dtype.descr]
                               for name, table in self.tables.items()},
                    "events": list(EVENTS), "units": self.units}
            (self.directory / "meta.json").write_text(json.dumps(meta, indent=1))

    def _path(self, name):
        return self.directory / f"{name}.bin" if self.directory is not None else None

    def row(self, values: tuple):
        for sink in self._row_sinks:
            sink(values)

    def impact(self, values: tuple):
        self.tables["impacts"].append(values)
        for observer in self.observers:
            observer.impact(values)

    def state(self) -> dict:
        """Record counts and observer states, after flushing every table to disk."""
        for table in self.tables.values():
            table.flush(sync=True)
        return {"counts": {name: len(table) for name, table in self.tables.items()},
                "observers": {o.name: o.state() for o in self.observers}}

    def restore_observers(self, state: dict):
        for observer in self.observers:
            observer.restore(state["observers"][observer.name])

    def finish(self, stop_time: float):
        for observer in self.observers:
            observer.finish(stop_time)
        for table in self.tables.values():
            table.flush()

    def close(self):
        for table in self.tables.values():
            table.close()

    def remove_tables(self):
        """Delete the tables' files (their data is exported); meta.json stays."""
        self.close()
        for table in self.tables.values():
            if table.path is not None:
                table.path.unlink(missing_ok=True)


def read_columns(out_dir) -> list:
    """(name, dtype, unit) of the timeseries columns of the spool in ``out_dir``."""
    meta = json.loads((Path(out_dir) / SPOOL / "meta.json").read_text())
    return [(name, dtype, meta["units"][name]) for name, dtype in meta["tables"]["timeseries"]]


class WindowStatistics:
    """Per-window statistics: energy, average power, peak |voltage|, impacts.

    A window closes at the first output row at or after ``window_s`` past its start (the
    last one at the run's last row), so its ends lie on the output grid and its energy is
    the exact difference of the harvested energy there. The peak is over the recorded
    points (output grid and events); impacts are counted in the window they are recorded in.
    """

    name = "windows"

    def __init__(self, window_s: float, energy: str = "piezo.energy",
                 voltage: str = "piezo.voltage"):
        self.window_s, self.energy_key, self.voltage_key = window_s, energy, voltage
        self.table = None
        self._open = None           # [start, energy at start, peak |v|, impacts]
        self._last = None           # (time, energy) of the last row

    def attach(self, table, columns):
        """Write to ``table``; rows are tuples in ``columns`` order."""
        self.table = table
        self._at = [columns.index(c) for c in ("time", self.energy_key, self.voltage_key,
                                               "event")]

    def row(self, row: tuple):
        at_t, at_e, at_v, at_event = self._at
        t, energy, v = row[at_t], row[at_e], abs(row[at_v])
        self._last = (t, energy)
        if self._open is None:
            self._open = [t, energy, v, 0]
            return
        window = self._open
        if v > window[2]:
            window[2] = v
        if row[at_event] == _OUTPUT and t >= window[0] + self.window_s * (1 - 1e-9):
            self._close(t, energy)
            self._open = [t, energy, v, 0]

    def _close(self, t, energy):
        start, e0, peak, impacts = self._open
        if t > start:
            self.table.append((start, t, energy - e0, (energy - e0) / (t - start), peak,
                               impacts))

    def impact(self, values: tuple):
        if self._open is not None:
            self._open[3] += 1

    def finish(self, stop_time: float):
        if self._open is not None:
            self._close(*self._last)
            self._open = None

    def state(self):
        return {"open": self._open, "last": self._last}

    def restore(self, state):
        self._open, self._last = state["open"], state["last"] and tuple(state["last"])
