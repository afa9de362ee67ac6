"""``Result``: what a run produced, as numpy arrays.

``result.time`` (s) and ``result.timeseries[column]`` are the recorded rows by column (the
columns of ``timeseries.csv``: ``time``, ``event``, ``driving.z`` (m), ``driving.zdot`` (m/s),
``piezo.z``, ``piezo.zdot``, ``piezo.voltage`` (V), ``piezo.power`` (W), ``piezo.energy`` (J),
``controller.x`` (m), ``controller.engaged``, ``contact.force`` (N)); ``result.impacts`` and
``result.phases`` are numpy structured arrays (fields as in ``impacts.csv`` and
``phases.csv``); ``result.summary`` is the dict of ``summary.json``, whose keys also read as
attributes (``result.average_power_w``).
"""
from pathlib import Path

import numpy as np

IMPACT_FIELDS = ("t", "z", "vd_before", "vp_before", "vd_after", "vp_after", "impulse")
_PHASE_DTYPE = [("phase", "U16"), ("start", float), ("end", float)]


def _column(values) -> np.ndarray:
    """One column as an array: text stays text, numbers become float."""
    if values and isinstance(values[0], str):
        return np.array(values, dtype=str)
    return np.array(values, dtype=float)


def columns(rows: list[dict]) -> dict:
    """Rows (dicts with the same keys) to ``{column: array}``."""
    names = list(rows[0]) if rows else []
    return {name: _column([row[name] for row in rows]) for name in names}


def structured(rows: list[dict], dtype) -> np.ndarray:
    """Rows (dicts) to a numpy structured array of ``dtype``."""
    fields = [name for name, _ in dtype]
    return np.array([tuple(row[f] for f in fields) for row in rows], dtype=dtype)


def impact_array(impacts: list[dict]) -> np.ndarray:
    return structured(impacts, [(name, float) for name in IMPACT_FIELDS])


def phase_array(intervals: list[dict]) -> np.ndarray:
    return structured(intervals, _PHASE_DTYPE)


class Result:
    """A finished (or failed) run: arrays of its records, its summary, its config.

    ``timeseries``: ``{column: np.ndarray}``; ``impacts``, ``phases``: structured arrays;
    ``summary``: dict (``average_power_w`` in W, ``energy_j`` in J, ``impacts``, ...);
    ``error``: why the run ended early, else None; ``config``: the validated config;
    ``out_dir``: where its files are, if written.
    """

    def __init__(self, summary: dict, timeseries: dict, impacts: np.ndarray,
                 phases: np.ndarray, error: str | None = None, config: dict | None = None,
                 out_dir=None):
        self.summary = summary
        self.timeseries = timeseries
        self.impacts = impacts
        self.phases = phases
        self.error = error
        self.config = config or {}
        self.out_dir = Path(out_dir) if out_dir is not None else None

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

    def average_power_after(self, time: float) -> float:
        """Average harvested power (W) from ``time`` (s) to the end, skipping a transient."""
        t, energy = self.time, self.timeseries["piezo.energy"]
        keep = t >= time
        if keep.sum() < 2 or t[keep][-1] <= t[keep][0]:
            return self.summary["average_power_w"]
        return float((energy[keep][-1] - energy[keep][0]) / (t[keep][-1] - t[keep][0]))

    def peak_voltage_after(self, time: float = 0.0) -> float:
        """Largest |load voltage| (V) from ``time`` (s) to the end."""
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
            frequency_hz = self.config.get("excitation", {}).get("frequency_hz")
        label = {"run": self}
        paths = figures.tip_displacements(label, out) + figures.voltage_power(label, out)
        paths += figures.phase_portrait(self, out)
        if frequency_hz:
            paths += figures.impact_map(self, frequency_hz, out)
        return paths
