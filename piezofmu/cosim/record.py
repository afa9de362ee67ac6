"""Recording of a co-simulation: rows at output times and around every event, impacts.

Rows are written to ``timeseries.csv`` and ``impacts.csv`` as they come (flushed every
``flush_every`` rows and on close), so a run that stops early keeps what it did, and kept
in ``rows``/``impacts`` as dicts; or, with a ``sink`` (``piezofmu.run.store.RunStore``),
handed to it alone as tuples in column order (``sink.row(values)``, the event as its code
in ``sink.event_code``; ``sink.impact(values)`` in ``IMPACT_COLUMNS`` order), so that memory
does not grow.

Cost: a row is made at every output point, so it is built straight from the FMUs' batched
reads (``FmuInstance.read``) by positions found once: one C-level ``itemgetter`` per run of
consecutive columns of one FMU, no dict.
"""
import csv
from operator import itemgetter
from pathlib import Path

IMPACT_COLUMNS = ["t", "z", "vd_before", "vp_before", "vd_after", "vp_after", "impulse"]


def _getter(slots, booleans):
    """Values at ``slots`` of a batched read as a tuple; Booleans as 0/1."""
    if any(booleans):
        return lambda values: tuple(int(values[s]) if b else values[s]
                                    for s, b in zip(slots, booleans))
    if len(slots) == 1:
        slot = slots[0]
        return lambda values: (values[slot],)
    return itemgetter(*slots)


class Recorder:
    """``probes`` maps column names to (FmuInstance, variable); ``lower``/``upper`` name the
    column prefixes of the two contact tips (their ``zdot`` columns show the jump at impacts)."""

    def __init__(self, out_dir, probes: dict, lower: str = "driving", upper: str = "piezo",
                 flush_every: int = 200, sink=None):
        self.probes = probes
        self.columns = ["time", "event", *probes, "contact.force"]
        # runs of consecutive columns of one FMU: (fetch, getter) with getter(fetch()) their
        # values: from its batched read, or read by name where one is not a batched output
        self._reads = []
        for instance, variables in _runs(probes):
            try:
                slots = instance.slots(*variables)
            except KeyError:
                self._reads.append((_by_name(instance, variables), tuple))
                continue
            booleans = [instance.variables[v].type == "Boolean" for v in variables]
            self._reads.append((instance.read, _getter(slots, booleans)))
        # the tips' velocity columns, where pending impulses show (None: not recorded)
        self._zdot = tuple(self.columns.index(c) if c in self.columns else None
                           for c in (f"{lower}.zdot", f"{upper}.zdot"))
        self.lower, self.upper = lower, upper
        self.rows: list[dict] = []
        self.impacts: list[dict] = []
        self.flush_every = flush_every
        self._files = []
        self._ts = self._imp = None
        self.sink = sink
        self._event_code = sink.event_code if sink is not None else None
        if sink is not None and list(sink.columns) != self.columns:
            # rows are tuples: a column order that differs would shift every value
            raise ValueError(f"recorder columns {self.columns} differ from the sink's "
                             f"{list(sink.columns)}")
        if out_dir is not None and sink is None:
            out = Path(out_dir)
            out.mkdir(parents=True, exist_ok=True)
            self._ts = self._open(out / "timeseries.csv", self.columns)
            self._imp = self._open(out / "impacts.csv", IMPACT_COLUMNS)

    def _open(self, path, columns):
        handle = open(path, "w", newline="")
        self._files.append(handle)
        writer = csv.writer(handle)
        writer.writerow(columns)
        return writer

    def _write(self, writer, values: tuple, store, columns):
        store.append(dict(zip(columns, values)))
        if writer is not None:
            writer.writerow(values)
            if len(store) % self.flush_every == 0:
                for handle in self._files:
                    handle.flush()

    def values(self, master, event) -> tuple:
        """The row now, in ``columns`` order (``event`` as given)."""
        row = (master.time, event)
        for fetch, getter in self._reads:
            row += getter(fetch())
        row += (master.force if master.stuck else 0.0,)
        if master.pending_velocities is not None:   # impulses set, applied at the next step
            row = self._with_velocities(row, master.pending_velocities)
        return row

    def _with_velocities(self, row: tuple, velocities) -> tuple:
        row = list(row)
        for at, value in zip(self._zdot, velocities):
            if at is not None:
                row[at] = value
        return tuple(row)

    def _event(self, event: str):
        return self._event_code[event] if self.sink is not None else event

    def row(self, master, event: str):
        values = self.values(master, self._event(event))
        if self.sink is not None:
            return self.sink.row(values)
        self._row(values)

    def _row(self, values: tuple):
        """A row into the CSV file and ``rows`` (no sink)."""
        self._write(self._ts, values, self.rows, self.columns)

    def impact(self, master, outcome):
        """Rows just before and after an impact, and its line in impacts.csv."""
        before = self._with_velocities(self.values(master, self._event("before_impact")),
                                       (outcome.vd_before, outcome.vp_before))
        after = self._with_velocities(before[:1] + (self._event("after_impact"),) + before[2:],
                                      (outcome.vd_after, outcome.vp_after))
        for row in (before, after):
            self.sink.row(row) if self.sink is not None else self._row(row)
        impact = (master.time, master.upper.get("z"), outcome.vd_before, outcome.vp_before,
                  outcome.vd_after, outcome.vp_after, outcome.impulse)
        if self.sink is not None:
            return self.sink.impact(impact)
        self._write(self._imp, impact, self.impacts, IMPACT_COLUMNS)

    def close(self):
        for handle in self._files:
            handle.close()
        self._files = []


def _by_name(instance, variables):
    def fetch():
        values = instance.get(*variables)
        values = values if len(variables) > 1 else [values]
        return tuple(int(v) if isinstance(v, bool) else float(v) for v in values)
    return fetch


def _runs(probes: dict):
    """(instance, [variables]) of consecutive probe columns of one FMU, in column order."""
    runs = []
    for instance, variable in probes.values():
        if runs and runs[-1][0] is instance:
            runs[-1][1].append(variable)
        else:
            runs.append((instance, [variable]))
    return runs
