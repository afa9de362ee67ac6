#!/usr/bin/env python3
"""Bandwidth of the up-conversion harvester against the directly excited bimorph, from one
chirp: ``python examples/chirp_bandwidth.py [--config examples/model1_chirp.toml]
[--out out/chirp_bandwidth]``.

Both see the same base motion (the config's chirp, through the BaseExcitation FMU): the
impact-driven harvester by ``piezofmu.run.simulation`` (exact impacts), the bimorph
clamped on the base by ``piezofmu.studies.direct.run_with_excitation``. The harvested
power is averaged over windows of ``--window`` seconds and plotted against the chirp's
instantaneous frequency at the window's centre (one plot, power on a log scale). The
sweep is slow against the driving beam's response time (see the config), so each window
is close to the steady state at its frequency; a faster sweep would smear the peak toward
higher frequencies. The first window holds the start from rest. Prints each curve's peak
and its half-power band (frequencies whose window power is at least half the peak) when
the peak lies inside the sweep.
"""
import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from piezofmu.packaging.cache import ensure_fmus     # noqa: E402
from piezofmu.run import excitation                  # noqa: E402
from piezofmu.run.config import load_config          # noqa: E402
from piezofmu.run.simulation import simulate         # noqa: E402
from piezofmu.run.wiring import fmu_parameters       # noqa: E402
from piezofmu.studies import direct                  # noqa: E402


def windowed(time, energy, window):
    """(window centres (s), average power in each window (W)) from cumulative energy."""
    edges = np.arange(time[0], time[-1] + 1e-12, window)
    e = np.interp(edges, time, energy)
    return 0.5 * (edges[1:] + edges[:-1]), np.diff(e) / np.diff(edges)


def half_power_band(freq, power):
    above = freq[power >= 0.5 * power.max()]
    return float(above.min()), float(above.max())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=ROOT / "examples" / "model1_chirp.toml")
    parser.add_argument("--out", type=Path, default=Path("out/chirp_bandwidth"))
    parser.add_argument("--window", type=float, default=0.5, help="averaging window, s")
    parser.add_argument("--stop", type=float, default=None, help="override stop_time_s")
    args = parser.parse_args(argv)
    overrides = {} if args.stop is None else {"simulation.stop_time_s": args.stop}
    config = load_config(args.config, overrides)
    if config["excitation"]["kind"] != "chirp":
        print(f"{args.config}: excitation.kind must be 'chirp'", file=sys.stderr)
        return 2
    fmu_dir = ensure_fmus()
    motion = excitation.motion(config["excitation"])
    harvester = simulate(config, args.out / "harvester", fmu_dir)
    if harvester.error:
        print(f"harvester run failed: {harvester.error}", file=sys.stderr)
        return 1
    params = fmu_parameters(config)
    piezo = {k: v for k, v in params["piezo"].items()
             if k not in ("z_start", "zdot_start", "voltage_start", "base_excited")}
    sim = config["simulation"]
    bimorph = direct.run_with_excitation(fmu_dir, params["excitation"], piezo,
                                         sim["stop_time_s"], sim["max_step_s"])["series"]
    curves = {
        "impact-driven harvester (up-conversion)":
            windowed(harvester.time, harvester.timeseries["piezo.energy"], args.window),
        "directly excited bimorph": windowed(bimorph["time"], bimorph["energy"], args.window),
    }
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, (centre, power) in curves.items():
        freq = np.array([motion.frequency(t) for t in centre])
        ax.semilogy(freq, np.maximum(power, 1e-15), label=label)
        peak = int(np.argmax(power))
        lo, hi = half_power_band(freq, power)
        band = (f"half-power band {lo:.2f}-{hi:.2f} Hz" if 0 < peak < len(power) - 1 else
                "peak at an end of the sweep: its half-power band is not inside it")
        print(f"{label}: peak {power[peak]:.3g} W at {freq[peak]:.2f} Hz, {band}")
    (fa, pa), (fb, pb) = [([motion.frequency(t) for t in centre], power)
                          for centre, power in curves.values()]
    for target in (5.0, 10.0, 14.5):
        i, j = int(np.argmin(np.abs(np.array(fa) - target))), \
            int(np.argmin(np.abs(np.array(fb) - target)))
        print(f"at {fa[i]:.2f} Hz: harvester / directly excited = {pa[i] / pb[j]:.3g}")
    c = config["excitation"]
    ax.set_xlabel("instantaneous base frequency (Hz)")
    ax.set_ylabel(f"average power over {args.window:g} s (W)")
    ax.set_title(f"chirp {c['start_hz']:g}-{c['stop_hz']:g} Hz in {c['duration_s']:g} s, "
                 f"{(c['amplitude_m'] or 0) * 1e3:g} mm")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "power_vs_frequency.png"
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"written {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
