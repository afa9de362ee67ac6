"""Motion phases of Section 3.2.3 from the recorded events.

stick: the tips move together; chattering: a sequence of impacts that ends in stick;
free vibration: at least three piezo cycles between consecutive events; rapid impact:
fewer than three cycles between impacts, not ending in stick.
"""
import numpy as np

PHASES = ("stick", "chattering", "free_vibration", "rapid_impact")


def classify(rows: list[dict], stop_time: float, piezo_period: float,
             start_time: float = 0.0) -> list[dict]:
    """Intervals {'phase', 'start', 'end'} covering [start_time, stop_time]."""
    events = [(r["time"], r["event"]) for r in rows
              if r["event"] in ("after_impact", "stick", "release")]
    intervals, t, stuck = [], start_time, False
    for time, kind in events + [(stop_time, "end")]:
        if time > t:
            if stuck:
                phase = "stick"
            elif time - t >= 3 * piezo_period:
                phase = "free_vibration"
            else:
                phase = "rapid_impact"
            intervals.append({"phase": phase, "start": t, "end": time})
            t = time
        if kind == "stick":
            stuck = True
        elif kind == "release":
            stuck = False
    # the rapid impacts that lead straight into a stick are a chatter sequence
    for i, interval in enumerate(intervals):
        if interval["phase"] == "stick":
            k = i - 1
            while k >= 0 and intervals[k]["phase"] == "rapid_impact":
                intervals[k]["phase"] = "chattering"
                k -= 1
    return intervals


def shares(intervals: list[dict], rows: list[dict], energy_column: str = "piezo.energy"):
    """Each phase's share of time and of harvested energy (fractions of the totals)."""
    times = np.array([r["time"] for r in rows])
    energy = np.array([r[energy_column] for r in rows])
    total_time = sum(i["end"] - i["start"] for i in intervals) or 1.0
    total_energy = (energy[-1] - energy[0]) if len(energy) else 0.0
    out = {p: {"time_share": 0.0, "energy_share": 0.0, "time_s": 0.0, "energy_j": 0.0}
           for p in PHASES}
    for i in intervals:
        e = float(np.interp(i["end"], times, energy) - np.interp(i["start"], times, energy))
        out[i["phase"]]["time_s"] += i["end"] - i["start"]
        out[i["phase"]]["energy_j"] += e
    for p in PHASES:
        out[p]["time_share"] = out[p]["time_s"] / total_time
        out[p]["energy_share"] = float(out[p]["energy_j"] / total_energy) if total_energy else 0.0
    return out
