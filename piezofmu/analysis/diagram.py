"""Bifurcation diagrams: branches over a frequency range, branches.csv and the plots.

``bifurcation_diagram`` finds a P-n orbit at the start frequency (Newton from the steady
state of an exact event-driven run), continues it to the end of the range, restarts
beyond a branch end (grazing, failure) by a new search, and switches at every period
doubling of the primary branches onto the P-2n branch, which is continued away from the PD
point until it merges again (or leaves the range).
"""
import csv
from pathlib import Path

import numpy as np

from . import orbits, power, stability
from .continuation import BranchPoint, Continuation, halves_distance, switch_period_doubling
from .orbits import NoOrbitFound
from .system import NX, CoupledSystem


def _initial_state(system: CoupledSystem):
    ini = system.config["initial"]
    return system.from_tips(0.0, ini["driving_z_m"], ini["driving_zdot_m_per_s"],
                            ini["piezo_z_m"], ini["piezo_zdot_m_per_s"], ini["voltage_v"])


def find_start(config, frequency: float, n: int, m: int | None = None) -> orbits.PeriodicOrbit:
    """The admissible P-n orbit the harvester settles on at ``frequency`` (ValueError)."""
    system = CoupledSystem(config, frequency)
    m = m or orbits.default_impacts(system, n)
    orbit = orbits.find_orbit(system, n, m, y0=_initial_state(system))
    if n > 1:
        lower = repeats(orbit)
        if lower:
            raise NoOrbitFound(f"no periodic orbit found near {frequency:.6g} Hz (P-{n}, "
                               f"{m} impact(s)): the motion there is P-{lower} (Newton found "
                               f"it traversed {n // lower} times)")
    return orbit


def repeats(orbit, tol: float = 1e-6) -> int:
    """The smallest period d < n (in excitation periods) the orbit repeats with, or 0."""
    n, m = orbit.n, orbit.m
    for d in range(1, n):
        if n % d or m % (n // d):
            continue
        k = m // (n // d)
        shifted = np.roll(orbit.after[:, :NX], -k, axis=0)
        scale = np.max(np.abs(orbit.after[:, :NX]), axis=0) + 1e-300
        if np.max(np.abs(shifted - orbit.after[:, :NX]) / scale) < tol:
            return d
    return 0


def bifurcation_diagram(config, f_from: float, f_to: float, n: int = 1, m: int | None = None,
                        max_points: int = 400, switch: bool = True, max_branches: int = 12,
                        restarts: int = 4, log=print, on_point=None) -> list:
    """Branches (list of Branch) over [f_from, f_to]; raises ValueError when no orbit is
    found at f_from."""
    lo, hi = sorted((f_from, f_to))
    orbit = find_start(config, f_from, n, m)
    branches = []
    queue = [(orbit, f_to)]
    tries = 0
    while queue and len(branches) < max_branches:
        start, target = queue.pop(0)
        cont = Continuation(config, start, ds_max=0.05)
        branch = cont.run(start, target, max_points, name=f"P-{start.n} #{len(branches) + 1}",
                          on_point=on_point,
                          f_range=(lo, hi))
        branches.append(branch)
        log(f"{branch.name}: {len(branch.points)} points, {branch.points[0].frequency:.6g} -> "
            f"{branch.points[-1].frequency:.6g} Hz ({branch.end_reason})")
        if branch.end_reason != "end of the frequency range" and tries < restarts:
            up = target > start.frequency
            reached = max(p.frequency for p in branch.points) if up else \
                min(p.frequency for p in branch.points)
            step = 0.02 * (hi - lo)
            for k in range(1, 4):
                f = reached + (k * step if up else -k * step)
                if not lo <= f <= hi:
                    break
                tries += 1
                try:
                    found = find_start(config, f, n, m)
                except ValueError as error:
                    log(f"  restart at {f:.6g} Hz: {error}")
                    continue
                queue.append((found, target))
                break
    if switch:
        done = []          # PD frequencies already on a switched branch (its two ends)
        for branch in [b for b in branches if b.n == n]:
            for point in [p for p in branch.points if p.label == "PD"]:
                if len(branches) >= max_branches:
                    break
                if any(abs(point.frequency - f) <= 1e-7 * f for f in done):
                    continue
                sub = _switch(config, point, lo, hi, max_points, on_point)
                if sub is not None:
                    branches.append(sub)
                    done += [sub.points[0].frequency, sub.points[-1].frequency]
                    log(f"{sub.name}: {len(sub.points)} points, {sub.points[0].frequency:.6g}"
                        f" -> {sub.points[-1].frequency:.6g} Hz ({sub.end_reason})")
    return branches


def _switch(config, point: BranchPoint, lo, hi, max_points, on_point=None):
    found = switch_period_doubling(config, point.orbit)
    if found is None:
        return None
    p2, cont, direction = found
    branch = cont.run(p2, hi, max_points, name=f"P-{p2.n} from PD at {point.frequency:.6g} Hz",
                      f_range=(lo, hi), direction=direction, on_point=on_point,
                      stop=lambda o: "merged with the P-%d branch (PD)" % (o.n // 2)
                      if halves_distance(o) < 1e-4 else "")
    seed = orbits._orbit(point.orbit.system, p2.n, p2.directions,
                         np.concatenate([np.concatenate([point.orbit.times,
                                                         point.orbit.times
                                                         + point.orbit.duration]),
                                         np.vstack([point.orbit.after[:, :NX]] * 2).ravel()]))
    orbits.analyse(seed)
    branch.points.insert(0, BranchPoint(seed, "PD", Continuation.monitors(seed)))
    for p in branch.points[1:]:
        # where the P-2n branch meets the P-n one again its multiplier +1 is that PD seen
        # from the doubled orbit (a pitchfork of the P-2n equations), not a fold
        if p.label == "SN" and halves_distance(p.orbit) < 1e-3:
            p.label = "PD"
    return branch


# --- output ----------------------------------------------------------------------------
def _eig_string(values) -> str:
    return ";".join(f"{complex(v).real:.10g}{complex(v).imag:+.10g}j" for v in values)


BIFURCATIONS = ("SN", "PD", "NS", "grazing", "engagement boundary")


def _stability(orbit, located: bool) -> str:
    """stable / unstable (largest |multiplier| against 1), critical at a located point,
    grazing when the multipliers are undefined."""
    if not np.all(np.isfinite(orbit.eigenvalues)):
        return "grazing"
    if located:
        return "critical"
    return "stable" if stability.is_stable(orbit.eigenvalues) else "unstable"


def unique_points(branches):
    """(branch, point) pairs, each located point once: a switched branch starts on the
    PD of its parent (its doubled orbit), which is listed there already."""
    seen = []
    for b in branches:
        for p in b.points:
            if p.label in BIFURCATIONS:
                key = (p.label, p.frequency)
                if any(lab == key[0] and abs(f - key[1]) <= 1e-7 * abs(f) for lab, f in seen):
                    continue
                seen.append(key)
            yield b, p


def rows(branches) -> list:
    """One dict per branch point (the columns of branches.csv): ``stability`` (stable,
    unstable, critical at a located point, grazing) and ``bifurcation`` (SN, PD, NS,
    grazing, ... or empty) apart, ``point`` start/end; each located point once."""
    out = []
    for b, p in unique_points(branches):
        o = p.orbit
        located = p.label in BIFURCATIONS
        row = {"branch": b.name, "period": o.n, "impacts": o.m,
               "frequency_hz": o.frequency, "bifurcation": p.label if located else "",
               "point": "" if located else p.label,
               "stability": _stability(o, located),
               "admissible": int(bool(o.admissible)), "power_w": o.power,
               "direct_power_w": power.direct_power(o.system),
               "direct_power_optimal_load_w": power.direct_power(
                   o.system, power.optimal_load(o.system)),
               "max_abs_multiplier": float(np.max(np.abs(o.eigenvalues))),
               "eigenvalues": _eig_string(o.eigenvalues)}
        for i, v in enumerate(o.eigenvalues, 1):
            row[f"eig{i}_re"], row[f"eig{i}_im"] = complex(v).real, complex(v).imag
        for k, sp in enumerate(o.switching_points(), 1):
            row[f"t{k}_s"] = sp["t"]
            row[f"phase{k}"] = (sp["t"] / o.system.period) % 1.0
            row[f"z{k}_m"] = sp["z"]
            row[f"vd_after{k}_m_per_s"] = sp["vd_after"]
            row[f"vp_after{k}_m_per_s"] = sp["vp_after"]
            row[f"vd_before{k}_m_per_s"] = sp["vd_before"]
            row[f"vp_before{k}_m_per_s"] = sp["vp_before"]
            row[f"voltage{k}_v"] = sp["voltage"]
        out.append(row)
    return out


def write_csv(branches, path) -> Path:
    table = rows(branches)
    columns = []
    for row in table:
        for key in row:
            if key not in columns:
                columns.append(key)
    path = Path(path)
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        writer.writerows(table)
    return path


_MARKERS = {"SN": ("s", "tab:red"), "PD": ("D", "tab:purple"), "NS": ("o", "tab:green"),
            "grazing": ("x", "k"), "engagement boundary": ("+", "k")}


def stability_runs(points):
    """Consecutive runs of equal stability (boundary points shared). A located SN, PD or
    NS point is the boundary, whichever side of |lambda| = 1 rounding put it on."""
    out, current, flag = [], [], None
    for p in points:
        s = bool(np.max(np.abs(p.orbit.eigenvalues)) < 1.0)
        if p.label in ("SN", "PD", "NS") and current:
            current.append(p)
            out.append((s if flag is None else flag, current))
            current, flag = [p], None
            continue
        if flag is None or s == flag:
            current.append(p)
        else:
            current.append(p)
            out.append((flag, current))
            current = [p]
        flag = s
    if current:
        out.append((flag, current))
    return out


def _sweep_scatter(ax, sweeps, values, size=2):
    """Brute-force points (up: ^, down: v) of ``values(point) -> list`` at each frequency."""
    for direction, marker, color, label in (
            ("up", "^", "0.35", "brute force, sweep up"),
            ("down", "v", "0.35", "brute force, sweep down"),
            ("from NS", ".", "tab:green", "invariant circle past NS")):
        fs, vs = [], []
        for p in sweeps or []:
            if p.direction == direction:
                got = values(p)
                fs += [p.frequency] * len(got)
                vs += list(got)
        if fs:
            ax.plot(fs, vs, marker, color=color, ms=size, alpha=0.6, ls="", label=label)


def plot(branches, out_dir, config=None, f_range=None, sweeps=None) -> list:
    """switching.png/svg (impact phase, position, after-impact velocities versus f) and
    power.png/svg (average power, log scale, with the directly excited bimorph); with
    ``sweeps`` (brute_force.SweepPoint) the recorded impacts as bands of points beside
    the branches and their average power."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out_dir = Path(out_dir)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, axes = plt.subplots(2, 2, figsize=(11, 8), sharex=True)
    quantities = [("impact time t_k mod T (s)", lambda o, sp: sp["t"] % o.system.period),
                  ("impact position z_k (m)", lambda o, sp: sp["z"]),
                  ("driving tip velocity after impact (m/s)", lambda o, sp: sp["vd_after"]),
                  ("piezo tip velocity after impact (m/s)", lambda o, sp: sp["vp_after"])]
    for ax, (title, get) in zip(axes.ravel(), quantities):
        for bi, b in enumerate(branches):
            color = colors[bi % len(colors)]
            for ri, (stable, run) in enumerate(stability_runs(b.points)):
                f = [p.frequency for p in run]
                for k in range(b.points[0].orbit.m):
                    vals = [get(p.orbit, p.orbit.switching_points()[k]) for p in run]
                    ax.plot(f, vals, "-" if stable else "--", color=color, lw=1.2,
                            label=b.name if (k == 0 and ri == 0) else None)
            for p in b.special():
                marker, mc = _MARKERS.get(p.label, ("*", "k"))
                for sp in p.orbit.switching_points():
                    ax.plot(p.frequency, get(p.orbit, sp), marker, color=mc, ms=6, mfc="none")
        ax.set_ylabel(title)
        ax.grid(alpha=0.3)
    if sweeps:
        period = {p.frequency: 1.0 / p.frequency for p in sweeps}
        _sweep_scatter(axes[0, 0], sweeps,
                       lambda p: [ph * period[p.frequency] for ph in p.impact_phases])
        _sweep_scatter(axes[1, 0], sweeps, lambda p: p.velocities_after)
    for ax in axes[1]:
        ax.set_xlabel("excitation frequency (Hz)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    for label, (marker, mc) in _MARKERS.items():
        handles.append(plt.Line2D([], [], ls="", marker=marker, color=mc, mfc="none"))
        labels.append(label)
    handles += [plt.Line2D([], [], color="k"), plt.Line2D([], [], color="k", ls="--")]
    labels += ["stable", "unstable"]
    fig.legend(handles, labels, loc="upper center", ncol=5, fontsize=8)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    files = []
    for ext in ("png", "svg"):
        path = out_dir / f"switching.{ext}"
        fig.savefig(path, dpi=130)
        files.append(path)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 5))
    for bi, b in enumerate(branches):
        color = colors[bi % len(colors)]
        for ri, (stable, run) in enumerate(stability_runs(b.points)):
            ax.semilogy([p.frequency for p in run], [max(p.orbit.power, 1e-300) for p in run],
                        "-" if stable else "--", color=color,
                        label=b.name if ri == 0 else None)
        for p in b.special():
            marker, mc = _MARKERS.get(p.label, ("*", "k"))
            ax.semilogy(p.frequency, p.orbit.power, marker, color=mc, mfc="none")
    _sweep_scatter(ax, sweeps, lambda p: [p.average_power] if p.average_power > 0 else [], 5)
    if branches:
        fs = [p.frequency for b in branches for p in b.points]
        lo, hi = f_range if f_range else (min(fs), max(fs))
        grid = np.linspace(lo, hi, 200)
        system_config = config if config is not None else branches[0].points[0].orbit.system.config
        systems = [CoupledSystem(system_config, f) for f in grid]
        direct = [power.direct_power(s) for s in systems]
        ax.semilogy(grid, direct, color="0.4", lw=1.5, label="directly excited bimorph")
        ax.semilogy(grid, [power.direct_power(s, power.optimal_load(s)) for s in systems],
                    color="0.4", lw=1.5, ls=":", label="the same on its optimal load")
        # near a zero-speed grazing the power goes to 0: keep the scale on the rest
        typical = [p.orbit.power for b in branches for p in b.points if p.orbit.power > 0]
        floor = min(min(direct), np.percentile(typical, 5) if typical else min(direct))
        ax.set_ylim(bottom=floor / 10.0)
    ax.set_xlabel("excitation frequency (Hz)")
    ax.set_ylabel("average harvested power (W)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    for ext in ("png", "svg"):
        path = out_dir / f"power.{ext}"
        fig.savefig(path, dpi=130)
        files.append(path)
    plt.close(fig)
    return files


def summary(branches) -> list:
    """Text lines: each branch and its special points (each located point once)."""
    lines = []
    once = {id(p) for _, p in unique_points(branches)}
    for b in branches:
        fs = [p.frequency for p in b.points]
        lines.append(f"{b.name}: {len(b.points)} points over {min(fs):.6g}-{max(fs):.6g} Hz; "
                     f"ends: {b.end_reason}")
        for p in [q for q in b.special() if id(q) in once]:
            ev = p.orbit.eigenvalues
            k = int(np.argmin(np.abs(np.abs(ev) - 1.0)))
            lines.append(f"  {p.label:>8s} at {p.frequency:.9g} Hz (multiplier "
                         f"{complex(ev[k]).real:.6g}{complex(ev[k]).imag:+.3g}j, power "
                         f"{p.orbit.power:.4g} W)")
    return lines
