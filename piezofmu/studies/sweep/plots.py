"""Figures of a finished sweep: lines in 1-D, a heat map in 2-D."""
import math
from pathlib import Path

from ...run.guards import BACKWARD_COUPLING_WARNING
from .grid import _fmt, normalize_axes


#: Unit suffixes of config keys (the schema writes the unit into the name), longest first.
_UNITS = [("_m2_per_s4_per_hz", "m²/s⁴/Hz"), ("_m_per_s2", "m/s²"), ("_kg_per_m3", "kg/m³"), ("_m_per_s", "m/s"), ("_n_per_m", "N/m"), ("_n_per_v", "N/V"),
          ("_f_per_m", "F/m"), ("_m_per_v", "m/V"), ("_hz", "Hz"), ("_ohm", "Ω"), ("_kg", "kg"),
          ("_pa", "Pa"), ("_rad", "rad"), ("_m", "m"), ("_s", "s"), ("_f", "F"), ("_v", "V")]
_SECTIONS = {"excitation": "excitation", "driving_beam": "driving beam", "piezo": "bimorph",
             "contact": "contact", "controller": "controller", "simulation": "simulation",
             "initial": "initial"}


def axis_label(key: str) -> str:
    """A config key as a quantity and its unit: 'excitation.frequency_hz' -> 'excitation
    frequency (Hz)', 'contact.restitution' -> 'contact restitution'."""
    section, _, name = key.partition(".")
    suffix, unit = next(((s, u) for s, u in _UNITS if name.endswith(s)), ("", None))
    words = f"{_SECTIONS.get(section, section)} {name[:len(name) - len(suffix)].replace('_', ' ')}"
    return f"{words} ({unit})" if unit else words


def _numeric(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _geometric(values) -> bool:
    """Positive values evenly spaced in log (and not in linear): drawn on a log axis."""
    if not _numeric(values) or len(values) < 3 or min(values) <= 0:
        return False
    v = sorted(values)
    steps = [b - a for a, b in zip(v, v[1:])]
    ratios = [math.log(b / a) for a, b in zip(v, v[1:])]
    close = lambda xs: max(xs) - min(xs) <= 1e-6 * max(abs(x) for x in xs)  # noqa: E731
    return close(ratios) and not close(steps)


def _edges(centers: list[float], log: bool) -> list[float]:
    """Cell edges around sorted cell centers (midpoints; geometric midpoints on log). The
    outer edges are the first and last values, so the axes stay within the swept range
    (the border cells are half cells)."""
    c = [math.log(x) for x in centers] if log else list(centers)
    if len(c) == 1:
        e = [c[0] - 0.5, c[0] + 0.5] if not log else [c[0] - 0.1, c[0] + 0.1]
    else:
        mids = [(a + b) / 2 for a, b in zip(c, c[1:])]
        e = [c[0], *mids, c[-1]]
    return [math.exp(x) for x in e] if log else e


def _save(fig, stem: str, out_dir: Path) -> list[Path]:
    paths = [out_dir / f"{stem}.png", out_dir / f"{stem}.svg"]
    fig.savefig(paths[0], dpi=150)
    fig.savefig(paths[1], metadata={"Date": None})
    return paths


def plot_sweep(rows, axes, out_dir) -> list[Path]:
    """Plot a 1-D sweep (average power on log y, impacts) or a 2-D one (heat map of average
    power, log colors); writes sweep.png/svg or sweep_heatmap.png/svg into ``out_dir``.
    Failed points and points without positive power are left out (blank cells)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return _save(*sweep_figure(rows, axes), out_dir)


def sweep_figure(rows, axes):
    """(matplotlib Figure, file stem) of ``plot_sweep``."""
    from matplotlib.figure import Figure   # Agg canvas, no pyplot state
    axes = normalize_axes(axes)
    by_index = {row["index"]: row for row in rows}

    def power(index):
        row = by_index.get(index)
        if row is None or row.get("error") or row.get("average_power_w") is None:
            return None
        return row["average_power_w"] if row["average_power_w"] > 0 else None

    failed = sum(1 for row in rows if row.get("error"))
    note = f" ({failed} failed point{'s' if failed != 1 else ''} left out)" if failed else ""
    if any(BACKWARD_COUPLING_WARNING in (row.get("warnings") or "") for row in rows):
        note += "\nbackward_coupling = false: power not drawn from the mechanics"
    if len(axes) == 1:
        key, values = axes[0]
        x = values if _numeric(values) else [_fmt(v) for v in values]
        fig = Figure(figsize=(6.4, 6.0), layout="constrained")
        top, bottom = fig.subplots(2, 1, sharex=True)
        shown = [(x[i], power(i)) for i in range(len(values)) if power(i) is not None]
        if shown:
            top.plot(*zip(*shown), "o-", color="C0")
        top.set_yscale("log")
        top.set_ylabel("average power (W)")
        top.set_title(f"sweep over {axis_label(key)}{note}", fontsize=10)
        counted = [(x[i], by_index[i]["impacts"]) for i in range(len(values))
                   if i in by_index and not by_index[i].get("error")
                   and by_index[i].get("impacts") is not None]
        if counted:
            bottom.plot(*zip(*counted), "s-", color="C1")
        bottom.set_ylabel("impacts")
        bottom.set_xlabel(axis_label(key))
        if _geometric(values):
            bottom.set_xscale("log")
        for ax in (top, bottom):
            ax.grid(True, which="both", alpha=0.3)
        return fig, "sweep"
    if len(axes) == 2:
        from matplotlib.colors import LogNorm
        import numpy as np
        (key1, v1), (key2, v2) = axes
        n2 = len(v2)
        grid = np.full((len(v2), len(v1)), np.nan)
        for index in range(len(v1) * n2):
            p = power(index)
            if p is not None:
                grid[index % n2, index // n2] = p

        def coordinates(values):
            if _numeric(values):
                order = sorted(range(len(values)), key=lambda i: values[i])
                log = _geometric(values) or (min(values) > 0 and len(values) == 2
                                             and max(values) / min(values) >= 10)
                return order, _edges([values[i] for i in order], log), log, None
            order = list(range(len(values)))
            return order, [i - 0.5 for i in range(len(values) + 1)], False, \
                [_fmt(v) for v in values]

        o1, e1, log1, labels1 = coordinates(v1)
        o2, e2, log2, labels2 = coordinates(v2)
        grid = grid[np.ix_(o2, o1)]
        fig = Figure(figsize=(6.4, 5.0), layout="constrained")
        ax = fig.subplots()
        data = np.ma.masked_invalid(grid)
        if data.count():
            mesh = ax.pcolormesh(e1, e2, data, shading="flat", cmap="viridis",
                                 norm=LogNorm(vmin=data.min(), vmax=max(data.max(),
                                                                         data.min() * 1.0001)))
            fig.colorbar(mesh, ax=ax, label="average power (W)")
        else:
            ax.set_xlim(e1[0], e1[-1])
            ax.set_ylim(e2[0], e2[-1])
            ax.text(0.5, 0.5, "no point with positive power", transform=ax.transAxes,
                    ha="center", va="center")
        for log, labels, scale, ticks, tick_labels in (
                (log1, labels1, ax.set_xscale, ax.set_xticks, ax.set_xticklabels),
                (log2, labels2, ax.set_yscale, ax.set_yticks, ax.set_yticklabels)):
            if log:
                scale("log")
            if labels is not None:
                ticks(range(len(labels)))
                tick_labels(labels)
        ax.set_xlabel(axis_label(key1))
        ax.set_ylabel(axis_label(key2))
        ax.set_xlim(e1[0], e1[-1])
        ax.set_ylim(e2[0], e2[-1])
        ax.set_title(f"average power{note}")
        return fig, "sweep_heatmap"
    raise ValueError(f"plot_sweep draws 1-D and 2-D sweeps, got {len(axes)} axes")
