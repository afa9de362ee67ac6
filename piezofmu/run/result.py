"""``Result``: what a run produced, read back from disk on demand.

The arrays are not held while the run goes: ``simulate`` returns a Result over its spool
(``store.RunStore``), ``open_result(DIR)`` one over ``DIR/results.h5``. A column is read
(chunk by chunk, into one numpy array) the first time it is asked for and then kept.
"""
import json
from collections.abc import Mapping
from pathlib import Path

import h5py
import numpy as np

from .export import RESULTS_H5, units as store_units
from .phases import PHASES
from .store import EVENTS


class Summary(dict):
    """The run's summary (as in summary.json); its keys are also attributes."""

    def __getattr__(self, key):
        try:
            return self[key]
        except KeyError:
            raise AttributeError(key) from None


class _H5Table:
    """One group of a results.h5, read dataset by dataset."""

    def __init__(self, path, name):
        self.path, self.name = path, name
        with h5py.File(path, "r") as h5:
            self.names = tuple(h5[name].keys())

    def column(self, field):
        with h5py.File(self.path, "r") as h5:
            return h5[self.name][field][()]      # enums read as their uint8 codes


class Columns(Mapping):
    """column -> np.ndarray of one table, read on first access (labels as strings)."""

    def __init__(self, table, labels: dict | None = None):
        self._table, self._labels, self._cache = table, labels or {}, {}
        self._names = tuple(getattr(table, "names", None) or table.dtype.names)

    def __getitem__(self, name):
        if name not in self._names:
            raise KeyError(f"no column {name!r}; columns: {', '.join(self._names)}")
        if name not in self._cache:
            values = self._table.column(name)
            self._cache[name] = (np.array(self._labels[name])[values]
                                 if name in self._labels else values)
        return self._cache[name]

    def __iter__(self):
        return iter(self._names)

    def __len__(self):
        return len(self._names)


def _structured(columns: Columns) -> np.ndarray:
    arrays = [columns[name] for name in columns]
    n = len(arrays[0]) if arrays else 0
    out = np.zeros(n, [(name, a.dtype) for name, a in zip(columns, arrays)])
    for name, values in zip(columns, arrays):
        out[name] = values
    return out


class Result:
    """``time`` (s), ``timeseries`` (column -> array, columns as in timeseries.csv),
    ``impacts`` (structured: t, z, vd_before, vp_before, vd_after, vp_after, impulse),
    ``phases`` (structured: phase, start, end), ``windows`` (structured: start, end,
    energy_j, average_power_w, peak_voltage_v, impacts), ``summary`` (attribute access),
    ``units`` (table -> column -> unit), ``error``, ``config``, ``log``."""

    def __init__(self, tables: dict, summary: dict, config: dict, units: dict,
                 error=None, log=()):
        self._tables = tables
        self.summary = Summary(summary)
        self.config, self.units, self.error, self.log = config, units, error, list(log)
        self.timeseries = Columns(tables["timeseries"], {"event": EVENTS})
        self._structured = {}

    def __repr__(self):
        return (f"Result(rows={len(self.time)}, impacts={len(self.impacts)}, "
                f"average_power_w={self.summary.get('average_power_w')!r}, "
                f"error={self.error!r})")

    @property
    def time(self) -> np.ndarray:
        return self.timeseries["time"]

    def _table(self, name, labels=None):
        if name not in self._structured:
            self._structured[name] = _structured(Columns(self._tables[name], labels))
        return self._structured[name]

    @property
    def impacts(self) -> np.ndarray:
        return self._table("impacts")

    @property
    def phases(self) -> np.ndarray:
        return self._table("phases", {"phase": PHASES})

    @property
    def windows(self) -> np.ndarray:
        return self._table("windows")

    def average_power_after(self, time: float) -> float:
        """Average harvested power (W) from ``time`` (s) to the end, skipping a transient:
        the energy difference between the first row at or after ``time`` and the last row
        (statistics-only runs: the windows that start at or after ``time``)."""
        t = self.time
        if len(t):
            energy = self.timeseries["piezo.energy"]
            i = int(np.searchsorted(t, time, "left"))
            if i < len(t) - 1 and t[-1] > t[i]:
                return float((energy[-1] - energy[i]) / (t[-1] - t[i]))
            return self.summary["average_power_w"]
        w = self.windows
        w = w[w["start"] >= time]
        if len(w) and w["end"][-1] > w["start"][0]:
            return float(w["energy_j"].sum() / (w["end"][-1] - w["start"][0]))
        return self.summary["average_power_w"]

    def plot(self, out_dir) -> list[Path]:
        """The run's figures (tip displacements, voltage and power, phase portrait, impact
        map) as PNG and SVG in ``out_dir``; the paths."""
        from . import figures
        f = self.config["excitation"]["frequency_hz"]
        return (figures.tip_displacements({"run": self}, out_dir)
                + figures.voltage_power({"run": self}, out_dir)
                + figures.phase_portrait(self, out_dir)
                + figures.impact_map(self, f, out_dir))


def from_store(store, summary, config, error=None, log=()) -> Result:
    return Result(dict(store.tables), summary, config, store_units(store), error, log)


def open_result(out_dir) -> Result:
    """The Result of a finished run from ``DIR/results.h5`` (or a path to the file)."""
    path = Path(out_dir)
    path = path / RESULTS_H5 if path.is_dir() else path
    meta = read_hdf5_meta(path)
    tables = {name: _H5Table(path, name) for name in ("timeseries", "impacts", "phases",
                                                       "windows")}
    summary = meta["summary"]
    return Result(tables, summary, meta["config"], meta["units"], summary.get("error"),
                  summary.get("log", ()))


def read_hdf5_meta(path) -> dict:
    """config, summary, fingerprint and units of a results.h5, without its data."""
    with h5py.File(path, "r") as h5:
        units = {name: {f: d.attrs["unit"] or None for f, d in h5[name].items()}
                 for name in ("timeseries", "impacts", "phases", "windows")}
        return {"units": units, **{k: json.loads(h5.attrs[k])
                                   for k in ("config", "summary", "fingerprint")}}
