"""Recording of a co-simulation: rows at output times and around every event, impacts.

Rows are written to ``timeseries.csv`` and ``impacts.csv`` as they come (flushed every
``flush_every`` rows and on close), so a run that stops early keeps what it did, and kept
in ``rows``/``impacts``; or, with a ``sink`` (``piezofmu.run.store.RunStore``), handed to
it alone (``sink.row(row)``, ``sink.impact(row)``), so that memory does not grow.
"""
import csv
from pathlib import Path

IMPACT_COLUMNS = ["t", "z", "vd_before", "vp_before", "vd_after", "vp_after", "impulse"]


class Recorder:
    """``probes`` maps column names to (FmuInstance, variable); ``lower``/``upper`` name the
    column prefixes of the two contact tips (their ``zdot`` columns show the jump at impacts)."""

    def __init__(self, out_dir, probes: dict, lower: str = "driving", upper: str = "piezo",
                 flush_every: int = 200, sink=None):
        self.probes = probes
        by_instance = {}
        for column, (instance, variable) in probes.items():
            by_instance.setdefault(instance, []).append((column, variable))
        # per FMU: (instance, [(column, slot in its batched read, is Boolean)]), or the
        # variables read by name where one is not a batched output
        self._reads = []
        for instance, columns in by_instance.items():
            try:
                slots = instance.slots(*(variable for _, variable in columns))
            except KeyError:
                self._reads.append((instance, columns, None))
                continue
            self._reads.append((instance, [(column, slot, instance.variables[variable].type
                                            == "Boolean")
                                           for (column, variable), slot in zip(columns, slots)],
                                True))
        self.columns = ["time", "event", *probes, "contact.force"]
        self.lower, self.upper = lower, upper
        self.rows: list[dict] = []
        self.impacts: list[dict] = []
        self.flush_every = flush_every
        self._files = []
        self._ts = self._imp = None
        self.sink = sink
        if out_dir is not None and sink is None:
            out = Path(out_dir)
            out.mkdir(parents=True, exist_ok=True)
            self._ts = self._open(out / "timeseries.csv", self.columns)
            self._imp = self._open(out / "impacts.csv", IMPACT_COLUMNS)

    def _open(self, path, columns):
        handle = open(path, "w", newline="")
        self._files.append(handle)
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        return writer

    def _write(self, writer, row, store):
        if self.sink is not None:
            return (self.sink.impact if store is self.impacts else self.sink.row)(row)
        store.append(row)
        if writer is not None:
            writer.writerow(row)
            if len(store) % self.flush_every == 0:
                for handle in self._files:
                    handle.flush()

    def snapshot(self, master, event: str) -> dict:
        row = {"time": master.time, "event": event}
        for instance, columns, batched in self._reads:
            if batched:
                values = instance.read()
                for column, slot, boolean in columns:
                    row[column] = int(values[slot]) if boolean else values[slot]
                continue
            values = instance.get(*(variable for _, variable in columns))
            values = values if len(columns) > 1 else [values]
            for (column, _), value in zip(columns, values):
                row[column] = int(value) if isinstance(value, bool) else float(value)
        row["contact.force"] = master.force if master.stuck else 0.0
        if master.pending_velocities is not None:   # impulses set, applied at the next step
            row[f"{self.lower}.zdot"], row[f"{self.upper}.zdot"] = master.pending_velocities
        return row

    def row(self, master, event: str):
        self._write(self._ts, self.snapshot(master, event), self.rows)

    def impact(self, master, outcome):
        """Rows just before and after an impact, and its line in impacts.csv."""
        before = self.snapshot(master, "before_impact")
        before[f"{self.lower}.zdot"], before[f"{self.upper}.zdot"] = (outcome.vd_before,
                                                                     outcome.vp_before)
        after = dict(before, event="after_impact")
        after[f"{self.lower}.zdot"], after[f"{self.upper}.zdot"] = outcome.vd_after, outcome.vp_after
        self._write(self._ts, before, self.rows)
        self._write(self._ts, after, self.rows)
        self._write(self._imp, {"t": master.time, "z": master.upper.get("z"),
                                "vd_before": outcome.vd_before, "vp_before": outcome.vp_before,
                                "vd_after": outcome.vd_after, "vp_after": outcome.vp_after,
                                "impulse": outcome.impulse}, self.impacts)

    def close(self):
        for handle in self._files:
            handle.close()
        self._files = []
