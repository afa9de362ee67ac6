"""Motion phases of Section 3.2.3 from the recorded events, classified as the rows pass.

stick: the tips move together; chattering: a sequence of impacts that ends in stick;
free vibration: at least three piezo cycles between consecutive events; rapid impact:
fewer than three cycles between impacts, not ending in stick.
"""
from .store import EVENTS

PHASES = ("stick", "chattering", "free_vibration", "rapid_impact")
_EVENTS = {EVENTS.index(kind): kind for kind in ("after_impact", "stick", "release")}


class PhaseTracker:
    """Streaming classifier (a ``RunStore`` observer): intervals go to ``table`` as
    (phase index, start, end) once their phase is known, and each phase's time and harvested
    energy are summed. Only the rapid impacts since the last other phase are held (they turn
    into chattering if a stick follows)."""

    name = "phases"

    def __init__(self, piezo_period: float, energy_column: str = "piezo.energy"):
        self.period, self.energy_key = piezo_period, energy_column
        self.table = None
        self.start = None           # (time, energy) at the start of the current interval
        self.first = self.last = None   # (time, energy) of the first and the last row
        self.stuck = False
        self.pending = []           # rapid-impact intervals [start, end, energy]
        self.totals = {p: [0.0, 0.0] for p in PHASES}   # time_s, energy_j

    def attach(self, table, columns):
        """Write to ``table``; rows are tuples in ``columns`` order (``event`` as its code,
        ``store.EVENTS``)."""
        self.table = table
        self._at = [columns.index(c) for c in ("time", self.energy_key, "event")]

    def row(self, row: tuple):
        at_t, at_e, at_event = self._at
        self.last = point = (row[at_t], row[at_e])
        if self.start is None:
            self.start = self.first = point
        kind = _EVENTS.get(row[at_event])
        if kind is not None:
            self._event(point, kind)

    def impact(self, values: tuple):
        pass

    def _event(self, point, kind: str):
        (t, e), (time, energy) = self.start, point
        if time > t:
            if self.stuck:
                phase = "stick"
            elif time - t >= 3 * self.period:
                phase = "free_vibration"
            else:
                phase = "rapid_impact"
            self._interval(phase, t, time, energy - e)
            self.start = point
        if kind == "stick":
            self.stuck = True
        elif kind == "release":
            self.stuck = False

    def _interval(self, phase, start, end, energy):
        if phase == "rapid_impact":
            self.pending.append([start, end, energy])
            return
        self._flush("chattering" if phase == "stick" else "rapid_impact")
        self._emit(phase, start, end, energy)

    def _flush(self, phase):
        for interval in self.pending:
            self._emit(phase, *interval)
        self.pending = []

    def _emit(self, phase, start, end, energy):
        self.table.append((PHASES.index(phase), start, end))
        self.totals[phase][0] += end - start
        self.totals[phase][1] += energy

    def finish(self, stop_time: float):
        """End the last interval at the last row (the run's end)."""
        if self.last is not None:
            self._event(self.last, "end")
        self._flush("rapid_impact")

    def shares(self) -> dict:
        """Each phase's time and energy, and its share of the totals (fractions)."""
        total_time = sum(time for time, _ in self.totals.values()) or 1.0
        total_energy = self.last[1] - self.first[1] if self.first else 0.0
        return {p: {"time_share": time / total_time,
                    "energy_share": float(energy / total_energy) if total_energy else 0.0,
                    "time_s": time, "energy_j": energy}
                for p, (time, energy) in self.totals.items()}

    def state(self):
        return {k: getattr(self, k) for k in ("start", "first", "last", "stuck", "pending",
                                              "totals")}

    def restore(self, state):
        for key, value in state.items():
            setattr(self, key, tuple(value) if key in ("start", "first", "last") and value
                    else value)
