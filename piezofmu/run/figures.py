"""Figures of a co-simulation result (matplotlib, Agg): each saved as PNG and SVG."""
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _save(fig, out_dir, name) -> list[Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{name}.{ext}" for ext in ("png", "svg")]
    for path in paths:
        fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return paths


def _columns(result, *names):
    return [result.timeseries[n] for n in names]


def tip_displacements(results: dict, out_dir, name="tip_displacements"):
    """Tips of both beams (mm) versus time for each labelled result, both measured from
    the bimorph tip's rest position (the driving tip rests gap_m below it)."""
    fig, axes = plt.subplots(len(results), 1, figsize=(8, 2.6 * len(results)), sharex=True,
                             squeeze=False)
    for ax, (label, result) in zip(axes[:, 0], results.items()):
        t, zd, zp = _columns(result, "time", "driving.z", "piezo.z")
        rest_gap = result.config["contact"]["gap_m"] if result.config else 0.0
        ax.plot(t, (zd - rest_gap) * 1e3, lw=0.8, label="driving beam")  # it rests below
        ax.plot(t, zp * 1e3, lw=0.8, label="piezo bimorph")
        impacts = result.impacts
        if len(impacts):
            ax.plot(impacts["t"], impacts["z"] * 1e3, "k.", ms=3, label="impacts")
        ax.set_ylabel("tip z (mm)")
        ax.set_title(label, fontsize=10)
        ax.legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("time (s)")
    return _save(fig, out_dir, name)


def voltage_power(results: dict, out_dir, name="voltage_power"):
    """Load voltage (V) and harvested power (W) versus time."""
    fig, (av, ap) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for label, result in results.items():
        t, v, p = _columns(result, "time", "piezo.voltage", "piezo.power")
        av.plot(t, v, lw=0.8, label=label)
        ap.plot(t, p * 1e3, lw=0.8, label=label)
    av.set_ylabel("voltage (V)")
    ap.set_ylabel("power (mW)")
    ap.set_xlabel("time (s)")
    av.legend(fontsize=8)
    return _save(fig, out_dir, name)


def phase_portrait(result, out_dir, name="phase_portrait"):
    """Bimorph tip velocity versus displacement."""
    z, zd = _columns(result, "piezo.z", "piezo.zdot")
    fig, ax = plt.subplots(figsize=(5, 4.5))
    ax.plot(z * 1e3, zd, lw=0.5)
    ax.set_xlabel("bimorph tip z (mm)")
    ax.set_ylabel("bimorph tip velocity (m/s)")
    return _save(fig, out_dir, name)


def impact_map(result, frequency_hz: float, out_dir, name="impact_map"):
    """Impact phase (excitation cycles) versus the driving beam's approach velocity;
    consecutive impacts joined, so a period-n motion shows as n points."""
    fig, ax = plt.subplots(figsize=(5, 4.5))
    impacts = result.impacts
    if len(impacts):
        phase = (impacts["t"] * frequency_hz) % 1.0
        speed = impacts["vd_before"] - impacts["vp_before"]
        ax.scatter(phase, speed, c=np.arange(len(phase)), s=8, cmap="viridis")
    ax.set_xlabel("impact phase (cycles of the base motion)")
    ax.set_ylabel("approach speed (m/s)")
    ax.set_xlim(0, 1)
    return _save(fig, out_dir, name)


def power_versus_frequency(curves: dict, out_dir, name="power_vs_frequency"):
    """Average power (W, log) versus frequency (Hz); ``curves`` maps label -> (f, P)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, (f, p) in curves.items():
        p = np.asarray(p, float)
        ax.semilogy(f, np.where(p > 0, p, math.nan), "o-", ms=3, label=label)
    ax.set_xlabel("excitation frequency (Hz)")
    ax.set_ylabel("average power (W)")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    return _save(fig, out_dir, name)
