"""``Result``: what a run produced, as numpy arrays read back from disk on demand.

``result.time`` (s) and ``result.timeseries[column]`` are the recorded rows by column (the
columns of ``timeseries.csv``: ``time``, ``event``, ``driving.z`` (m), ``driving.zdot`` (m/s),
``piezo.z``, ``piezo.zdot``, ``piezo.voltage`` (V), ``piezo.power`` (W), ``piezo.energy`` (J),
``controller.x`` (m) and ``controller.engaged`` in controlled mode, ``contact.force`` (N);
``result.units`` has
them all); ``result.impacts``, ``result.phases`` and ``result.windows`` are numpy structured
arrays (fields as in their CSV files); ``result.summary`` is the dict of ``summary.json``,
whose keys also read as attributes (``result.average_power_w``).

The arrays are not held while the run goes: ``simulate`` returns a Result over its spool
(``store.RunStore``), ``open_result(DIR)`` one over ``DIR/results.h5``. A column is read
(chunk by chunk, into one numpy array) the first time it is asked for and then kept.
"""
import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .excitation import sine_frequency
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
        import h5py             # here: a run without HDF5 output does not import it
        self.path, self.name = path, name
        with h5py.File(path, "r") as h5:
            self.names = tuple(h5[name].keys())

    def column(self, field):
        import h5py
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
    """A finished (or failed) run: arrays of its records, its summary, its config.

    ``timeseries``: ``{column: np.ndarray}``; ``impacts``, ``phases``, ``windows``
    (start, end, energy_j, average_power_w, peak_voltage_v, impacts): structured arrays;
    ``summary``: dict (``average_power_w`` in W, ``energy_j`` in J, ``impacts``, ...);
    ``units``: table -> column -> unit; ``error``: why the run ended early, else None;
    ``config``: the validated config; ``out_dir``: where its files are, if written.
    """

    def __init__(self, tables: dict, summary: dict, config: dict, units: dict,
                 error=None, out_dir=None):
        self._tables = tables
        self.summary = Summary(summary)
        self.config, self.units, self.error = config or {}, units, error
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.timeseries = Columns(tables["timeseries"], {"event": EVENTS})
        self._structured = {}

    def __getattr__(self, name):
        summary = self.__dict__.get("summary", {})
        if name in summary:
            return summary[name]
        raise AttributeError(f"Result has no attribute or summary key {name!r}")

    def __repr__(self) -> str:
        s = self.summary
        return (f"Result(average_power_w={s.get('average_power_w')!r}, "
                f"impacts={s.get('impacts')!r}, simulated_time_s={s.get('simulated_time_s')!r}, "
                f"error={self.error!r})")

    @property
    def time(self) -> np.ndarray:
        """Times of the recorded rows (s)."""
        return self.timeseries["time"]

    @property
    def log(self) -> list:
        return self.summary.get("log", [])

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
        (statistics-only runs: over the windows that start at or after ``time``)."""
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
            return float((w["energy_j"].sum()) / (w["end"][-1] - w["start"][0]))
        return self.summary["average_power_w"]

    def peak_voltage_after(self, time: float = 0.0) -> float:
        """Largest |load voltage| (V) recorded from ``time`` (s) to the end (statistics-only
        runs: of the windows that start at or after ``time``)."""
        if not len(self.time):
            w = self.windows[self.windows["start"] >= time]
            if not len(w):
                raise ValueError(f"no statistics window starts at or after t = {time} s")
            return float(np.max(w["peak_voltage_v"]))
        volts = self.timeseries["piezo.voltage"][self.time >= time]
        if not len(volts):
            raise ValueError(f"no recorded rows at or after t = {time} s")
        return float(np.max(np.abs(volts)))

    def plot(self, out_dir=None, frequency_hz: float | None = None) -> list[Path]:
        """The standard figures (tip displacements, voltage and power, phase portrait,
        impact map) as PNG and SVG in ``out_dir`` (default: ``<out_dir>/figures``)."""
        from . import figures
        out = Path(out_dir) if out_dir is not None else (
            self.out_dir / "figures" if self.out_dir is not None else Path("figures"))
        if frequency_hz is None:
            frequency_hz = sine_frequency(self.config)
        label = {figures.case_name(self): self}
        paths = figures.tip_displacements(label, out) + figures.voltage_power(label, out)
        paths += figures.phase_portrait(self, out)
        if frequency_hz:
            paths += figures.impact_map(self, frequency_hz, out)
        return paths


def from_store(store, summary, config, error=None, out_dir=None) -> Result:
    """The Result over a run's spool (``store.RunStore``)."""
    return Result(dict(store.tables), summary, config, store_units(store), error, out_dir)


def open_result(out_dir) -> Result:
    """The Result of a finished run from ``DIR/results.h5`` (or a path to the file)."""
    path = Path(out_dir)
    path = path / RESULTS_H5 if path.is_dir() else path
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: no such file (open_result reads the HDF5 results of a run with "
            f"output.format = \"hdf5\" or \"both\"; a CSV run's tables are its CSV files)")
    meta = read_hdf5_meta(path)
    tables = {name: _H5Table(path, name) for name in ("timeseries", "impacts", "phases",
                                                       "windows")}
    summary = meta["summary"]
    return Result(tables, summary, meta["config"], meta["units"], summary.get("error"),
                  path.parent)


def read_hdf5_meta(path) -> dict:
    """config, summary, fingerprint and units of a results.h5, without its data."""
    import h5py
    with h5py.File(path, "r") as h5:
        units = {name: {f: d.attrs["unit"] or None for f, d in h5[name].items()}
                 for name in ("timeseries", "impacts", "phases", "windows")}
        return {"units": units, **{k: json.loads(h5.attrs[k])
                                   for k in ("config", "summary", "fingerprint")}}
