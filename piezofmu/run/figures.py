"""Figures of a co-simulation result, each saved as PNG and SVG.

Drawn on matplotlib ``Figure`` objects, not pyplot: no global state and no backend switch,
so using them from a notebook leaves its inline backend alone. ``*_figure`` functions
return the figure; the others save it and return the paths.
"""
import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .excitation import sine_frequency, sine_period
from .wiring import build_models

FINE_POINTS_PER_PERIOD = 64     # phase portrait: points per bimorph period, at least


def _save(fig, out_dir, name) -> list[Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{name}.{ext}" for ext in ("png", "svg")]
    for path in paths:
        fig.savefig(path, dpi=130)
    return paths


def _columns(result, *names):
    return [result.timeseries[n] for n in names]


def case_name(result) -> str:
    """'bounce at 7.96 Hz' (or 'bounce, chirp base motion'): a result's contact mode and
    excitation."""
    c = result.config or {}
    if not c:
        return "run"
    f = sine_frequency(c)
    if f is None:
        return f"{c['contact']['mode']}, {c['excitation']['kind']} base motion"
    return f"{c['contact']['mode']} at {f:g} Hz"


def tip_displacements_figure(results: dict) -> Figure:
    """Tips of both beams (mm) versus time for each labelled result, both measured from
    the bimorph tip's rest position (the driving tip rests gap_m below it). The legend sits
    beside the axes, off the data."""
    fig = Figure(figsize=(9, 2.6 * len(results)), layout="constrained")
    axes = fig.subplots(len(results), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (label, result) in zip(axes, results.items()):
        t, zd, zp = _columns(result, "time", "driving.z", "piezo.z")
        rest_gap = result.config["contact"]["gap_m"] if result.config else 0.0
        ax.plot(t, (zd - rest_gap) * 1e3, lw=0.8, label="driving beam")  # it rests below
        ax.plot(t, zp * 1e3, lw=0.8, label="piezo bimorph")
        impacts = result.impacts
        if len(impacts):
            ax.plot(impacts["t"], impacts["z"] * 1e3, "k.", ms=3, label="impacts")
        ax.set_ylabel("tip z (mm)")
        ax.set_title(label, fontsize=10)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    axes[-1].set_xlabel("time (s)")
    return fig


def tip_displacements(results: dict, out_dir, name="tip_displacements"):
    return _save(tip_displacements_figure(results), out_dir, name)


def voltage_power(results: dict, out_dir, name="voltage_power"):
    """Load voltage (V) and harvested power (W) versus time."""
    fig = Figure(figsize=(8, 5), layout="constrained")
    av, ap = fig.subplots(2, 1, sharex=True)
    for label, result in results.items():
        t, v, p = _columns(result, "time", "piezo.voltage", "piezo.power")
        av.plot(t, v, lw=0.8, label=label)
        ap.plot(t, p * 1e3, lw=0.8, label=label)
    av.set_ylabel("voltage (V)")
    ap.set_ylabel("power (mW)")
    ap.set_xlabel("time (s)")
    av.legend(fontsize=8)
    return _save(fig, out_dir, name)


def fine_bimorph_track(result, t_from: float = 0.0,
                       points_per_period: int = FINE_POINTS_PER_PERIOD):
    """(t, z, zdot) of the bimorph tip (s, m, m/s) from ``t_from`` to the end of the record,
    with at least ``points_per_period`` points per bimorph period.

    The record holds the output grid and the events only, too coarse for the bimorph's
    ringing. Each recorded interval is filled in by stepping the bimorph's own exact model
    (the ``physics`` object its FMU runs) from the row that starts it, under the contact
    force held there; so the track is the FMU's motion, not an interpolation.
    """
    piezo = build_models(result.config)["piezo"]
    period = 2 * math.pi / piezo.model.natural_frequency
    t, z, zd, v, force = _columns(result, "time", "piezo.z", "piezo.zdot", "piezo.voltage",
                                  "contact.force")
    if piezo.model.base_excited and sine_frequency(result.config) is None:
        keep = t >= t_from      # its base follows an input the record does not hold
        return t[keep], z[keep], zd[keep]
    out_t, out_z, out_zd = [], [], []
    for i in np.flatnonzero((t[:-1] >= t_from) & (np.diff(t) > 0.0)):
        h = t[i + 1] - t[i]
        n = max(1, math.ceil(h / period * points_per_period))
        piezo.set_initial(t[i], z[i], zd[i], v[i])
        out_t.append(t[i]), out_z.append(z[i]), out_zd.append(zd[i])
        for _ in range(n - 1):
            piezo.step(h / n, force[i])
            out_t.append(piezo.time), out_z.append(piezo.z), out_zd.append(piezo.zdot)
        # the recorded end (before an impact: the velocity before the jump)
        out_t.append(t[i + 1]), out_z.append(z[i + 1]), out_zd.append(zd[i + 1])
    return np.array(out_t), np.array(out_z), np.array(out_zd)


def phase_portrait_figure(result, label: str | None = None, cycles: int = 2) -> Figure:
    """Bimorph tip velocity versus displacement over the last ``cycles`` base periods (the
    steady motion, not the transient; without one base frequency, the last fifth of the
    run), drawn from ``fine_bimorph_track``."""
    period = sine_period(result.config)
    t0, t_end = float(result.time[0]), float(result.time[-1])
    t_from = max(t0, t_end - (cycles * period if period else 0.2 * (t_end - t0)))
    _, z, zd = fine_bimorph_track(result, t_from)
    fig = Figure(figsize=(5.5, 4.5), layout="constrained")
    ax = fig.subplots()
    ax.plot(z * 1e3, zd, lw=0.6)
    ax.set_xlabel("bimorph tip z (mm)")
    ax.set_ylabel("bimorph tip velocity (m/s)")
    ax.set_title(f"{label or case_name(result)}: t = {t_from:.3g} to {t_end:.3g} s",
                 fontsize=10)
    return fig


def phase_portrait(result, out_dir, name="phase_portrait", label: str | None = None):
    return _save(phase_portrait_figure(result, label), out_dir, name)


def unwrapped_phase(t, frequency_hz: float) -> np.ndarray:
    """Impact phases t f mod 1 (cycles), shifted by whole cycles so that the largest empty
    arc of the circle falls outside them: a cluster around 0 stays one cluster."""
    phase = np.sort((np.asarray(t) * frequency_hz) % 1.0)
    if len(phase) < 2:
        return (np.asarray(t) * frequency_hz) % 1.0
    gaps = np.diff(np.append(phase, phase[0] + 1.0))
    start = phase[(int(np.argmax(gaps)) + 1) % len(phase)]     # first phase after the gap
    shifted = ((np.asarray(t) * frequency_hz) - start) % 1.0 + start
    return shifted - 1.0 if shifted.max() >= 1.0 else shifted     # wrapped: centre on 0


def impact_map_figure(result, frequency_hz: float, label: str | None = None) -> Figure:
    """Impact phase (cycles of the base motion) versus approach speed, coloured by the
    impact time (colour bar), titled with the case; the phase axis spans the impacts (a
    settled period-n motion shows as n points)."""
    fig = Figure(figsize=(5.8, 4.5), layout="constrained")
    ax = fig.subplots()
    impacts = result.impacts
    ax.set_title(f"{label or case_name(result)}: {len(impacts)} impacts", fontsize=10)
    ax.set_xlabel("impact phase (cycles of the base motion)")
    ax.set_ylabel("approach speed (m/s)")
    if not len(impacts):
        ax.set_xlim(0, 1)
        ax.text(0.5, 0.5, "no impacts", transform=ax.transAxes, ha="center", va="center")
        return fig
    phase = unwrapped_phase(impacts["t"], frequency_hz)
    speed = impacts["vd_before"] - impacts["vp_before"]
    points = ax.scatter(phase, speed, c=impacts["t"], s=10, cmap="viridis")
    fig.colorbar(points, ax=ax, label="impact time (s)")
    span = phase.max() - phase.min()
    pad = max(0.05 * span, 0.01)
    ax.set_xlim(phase.min() - pad, phase.max() + pad)
    return fig


def impact_map(result, frequency_hz: float, out_dir, name="impact_map",
               label: str | None = None):
    return _save(impact_map_figure(result, frequency_hz, label), out_dir, name)


def power_versus_frequency(curves: dict, out_dir, name="power_vs_frequency"):
    """Average power (W, log) versus frequency (Hz); ``curves`` maps label -> (f, P)."""
    fig = Figure(figsize=(6, 4), layout="constrained")
    ax = fig.subplots()
    for label, (f, p) in curves.items():
        p = np.asarray(p, float)
        ax.semilogy(f, np.where(p > 0, p, math.nan), "o-", ms=3, label=label)
    ax.set_xlabel("excitation frequency (Hz)")
    ax.set_ylabel("average power (W)")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    return _save(fig, out_dir, name)


def direct_response(runs: list, out_dir, name="direct_response"):
    """Load voltage (V) of the directly excited bimorph over the recorded periods, one panel
    per run of ``studies.direct.run`` (their amplitudes differ by orders of magnitude)."""
    fig = Figure(figsize=(8, 2.4 * len(runs)), layout="constrained")
    for ax, run in zip(fig.subplots(len(runs), 1, squeeze=False)[:, 0], runs):
        ax.plot(run["time"], run["voltage"] * 1e3, lw=0.8)
        ax.set_ylabel("voltage (mV)")
        ax.set_title(f"directly excited bimorph, {run['frequency_hz']:.4g} Hz, Q = "
                     f"{run['amplitude_m'] * 1e3:.3g} mm, R = {run['resistance_ohm'] / 1e3:g} "
                     f"kOhm: average {run['average_power_w']:.3g} W", fontsize=9)
        ax.set_xlabel("time (s)")
    return _save(fig, out_dir, name)
