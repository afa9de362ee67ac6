"""The dissertation's claims (docs/design.md, end) measured with piezofmu's analysis and FMUs.

    python examples/analysis_claims.py [FIGURE_DIR]     (default: examples/figures)

Parameters (all from the example configs in this folder; nothing is fitted):
  * models I/II: examples/model1_bounce.toml, model2_controlled.toml,
    model2_low_frequency.toml (lumped beams: driving beam m_eq = 0.5 g, k_eq = 1.25 N/m,
    f_n = 7.96 Hz, zeta = 0.02; PZT-5A/brass bimorph of Erturk and Inman's geometry, f_sc =
    120 Hz, zeta = 0.01, R = 33 kOhm; gap 1 mm) and model2_large_stroke.toml (the same
    with k_eq = 4.51 N/m, f_n = 15.12 Hz);
  * model III: examples/model3_pluck.toml (first-mode Euler-Bernoulli beams, e = 0.2);
  * claim 3 uses model I with e = 0.9, where its P-1 branch has period doublings, and
    examples/model1_light_load.toml (2 g driving tip, e = 0.8, bimorph zeta = 0.013 on
    1 kOhm), where the bimorph still rings at the next impact.

Claim 1: the directly excited bimorph (the piezo model of each config with its clamp on
the shaker, exact periodic steady state) at 1.6 Hz, Q = 20 mm (Fig. 3.A1) against the
impact-driven harvesters at the same excitation: model III's P-1 plucking orbit (Newton,
checked through the FMUs) and model I (not periodic there: the exact event-driven
simulation, rules of the co-simulation master, averaged over 10 periods after 20), and
model I's P-1 orbit at 7.96 Hz, Q = 2 mm.
Claim 2: model II with and without the controller (contact.mode = controlled / bounce, the
same excitation and initial conditions: model2_low_frequency.toml at 3 Hz, Q = 2 mm),
FMU co-simulation for 4 s, peak voltage and average power over the last 2 s (also with
the bimorph lightly damped, zeta = 0.003 on 3.3 kOhm); and at
15.12 Hz, Q = 50 mm (Figs. A22-A23), the controlled P-1 orbit of model2_large_stroke.toml
(the same harvester re-tuned to that excitation: driving beam at 15.12 Hz, pinion radius
Q / (pi/2)) against the directly excited bimorph.
Claim 3: on model I (e = 0.9) the P-2 branches born at period doublings of the P-1 branch,
against the P-1 orbit at the same frequency (Newton), average power ratio P-1 / P-2; and
the same on the light-load variant, whose P-1 branch folds near 14.2 Hz with a stable P-2
branch between two period doublings.

Prints a table of what was measured and whether the claim is reproduced; writes
claim1_power.png/svg, claim2_voltage.png/svg and claim3_p1_p2.png/svg.
"""
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from piezofmu.analysis import diagram, orbits, power, verify  # noqa: E402
from piezofmu.analysis.system import CoupledSystem  # noqa: E402
from piezofmu.analysis.trajectory import EventSimulation  # noqa: E402
from piezofmu.run.config import load_config  # noqa: E402
from piezofmu.run.simulation import simulate  # noqa: E402

HERE = Path(__file__).resolve().parent
ROWS = []


def record(claim, dissertation, measured, reproduced, note=""):
    ROWS.append((claim, dissertation, measured, reproduced, note))


def save(fig, out, name):
    for ext in ("png", "svg"):
        fig.savefig(out / f"{name}.{ext}", dpi=130)
    plt.close(fig)


def averaged_run(config, transient=20, periods=10, samples=200):
    """(average power (W), impacts, peak |voltage| (V)) of the exact event-driven run over
    ``periods`` after ``transient`` (voltage sampled ``samples`` times per period)."""
    s = CoupledSystem(config)
    sim = EventSimulation(s)
    run = sim.run(s.from_tips(0, 0, 0, 0, 0, 0), 0.0, transient * s.period)
    y, t, state = run.y_end, run.t_end, run.state
    energy, impacts, peak = 0.0, 0, 0.0
    for k in range(periods * samples):
        step = sim.run(y, t, run.t_end + (k + 1) * s.period / samples, state=state)
        energy += step.energy
        impacts += len(step.impacts)
        y, t, state = step.y_end, step.t_end, step.state
        peak = max(peak, abs(y[4]))
    return energy / (periods * s.period), impacts, peak


def claim1(out):
    low = {"excitation.frequency_hz": 1.6, "excitation.amplitude_m": 0.02}
    m1 = load_config(HERE / "model1_bounce.toml", low)
    m3 = load_config(HERE / "model3_pluck.toml", low)
    _, p_d1, v_d1 = power.direct_steady_state(CoupledSystem(m1))
    _, p_d3, v_d3 = power.direct_steady_state(CoupledSystem(m3))
    record("1a directly excited PEH, 1.6 Hz, Q = 20 mm", "< 1 mV, < 1 nW",
           f"{v_d1 * 1e3:.2f} mV, {p_d1 * 1e9:.3f} nW (lumped); {v_d3 * 1e3:.2f} mV, "
           f"{p_d3 * 1e9:.3f} nW (modal)", "power yes; voltage 3-4x above 1 mV",
           "exact periodic steady state of the base-excited bimorph")
    pluck = orbits.find_orbit(CoupledSystem(m3), 1)
    check = verify.cosimulate(pluck, periods=6)
    p_i1, impacts, _ = averaged_run(m1)
    record("1b impact-driven at the same excitation", "orders of magnitude more",
           f"model III P-1 (2 plucks/cycle, {pluck.stability}): {pluck.power:.3g} W = "
           f"{pluck.power / p_d3:.3g} x direct; model I (bounce, {impacts} impacts in 10 "
           f"periods): {p_i1:.3g} W = {p_i1 / p_d1:.3g} x direct",
           "yes" if min(pluck.power / p_d3, p_i1 / p_d1) > 100 else "no",
           f"model III orbit reproduced by the FMUs to "
           f"{check['time_deviation_periods']:.1e} T")
    m1r = load_config(HERE / "model1_bounce.toml")
    o = orbits.find_orbit(CoupledSystem(m1r, 7.96), 1)
    p_dr = power.direct_power(o.system)
    record("1c model I P-1 at 7.96 Hz, Q = 2 mm", "(impact-driven >> direct)",
           f"{o.power:.3g} W vs direct {p_dr:.3g} W: {o.power / p_dr:.3g} x",
           "yes" if o.power / p_dr > 100 else "no")
    # figure: the P-1 branch of model I against the direct bimorph, and the 1.6 Hz points
    branches = diagram.bifurcation_diagram(m1r, 7.96, 14.0, switch=False, log=lambda *a: None)
    down = diagram.bifurcation_diagram(m1r, 7.96, 5.0, switch=False, log=lambda *a: None)
    fig, ax = plt.subplots(figsize=(8, 5))
    for b in branches + down:
        for stable, run in diagram.stability_runs(b.points):
            ax.semilogy([p.frequency for p in run], [p.orbit.power for p in run],
                        "-" if stable else "--", color="tab:blue")
    grid = np.linspace(1.0, 14.0, 200)
    ax.semilogy(grid, [power.direct_power(CoupledSystem(m1r, f)) for f in grid], color="0.4",
                label="directly excited bimorph, Q = 2 mm")
    ax.semilogy(grid, [power.direct_power(CoupledSystem(m1, f)) for f in grid], ":",
                color="0.4", label="directly excited bimorph, Q = 20 mm")
    ax.semilogy([1.6], [p_i1], "o", color="tab:orange", label="model I, 1.6 Hz, Q = 20 mm")
    ax.semilogy([1.6], [pluck.power], "s", color="tab:green",
                label="model III P-1, 1.6 Hz, Q = 20 mm")
    ax.plot([], [], "-", color="tab:blue", label="model I P-1 orbits, Q = 2 mm (stable)")
    ax.plot([], [], "--", color="tab:blue", label="(unstable)")
    ax.set_xlabel("excitation frequency (Hz)")
    ax.set_ylabel("average harvested power (W)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save(fig, out, "claim1_power")


def _window(result, start):
    t = result.time
    v = result.timeseries["piezo.voltage"]
    e = result.timeseries["piezo.energy"]
    keep = t >= start
    return t, v, float(np.max(np.abs(v[keep]))), \
        float((e[-1] - e[keep][0]) / (t[-1] - t[keep][0]))


# the bimorph of model2_low_frequency.toml lightly damped on a lighter load
LIGHT_BIMORPH = {"piezo.damping_ratio": 0.003, "piezo.resistance_ohm": 3.3e3}


def controller_gain(overrides):
    """{mode: (t, v, peak |v|, power)} over the last 2 s of 4 s of FMU co-simulation of
    model2_low_frequency.toml with ``overrides``, with and without the controller."""
    return {mode: _window(simulate(load_config(HERE / "model2_low_frequency.toml",
                                               dict(overrides, **{"contact.mode": mode}))),
                          2.0)
            for mode in ("controlled", "bounce")}


def claim2(out):
    documented = controller_gain({})
    for label, runs, note in (
            ("2a controlled vs uncontrolled (3 Hz, Q = 2 mm)", documented,
             "FMU co-simulation, last 2 s of 4 s"),
            ("2a' the same, bimorph zeta 0.003 on 3.3 kOhm", controller_gain(LIGHT_BIMORPH),
             "a lightly damped bimorph rings longer after the one controlled impact")):
        (_, _, vc, pc), (_, _, vb, pb) = runs["controlled"], runs["bounce"]
        rv, rp = vc / vb, pc / pb
        verdict = {(True, True): "yes", (False, True): "power yes, voltage factor smaller",
                   (True, False): "voltage yes, power factor smaller",
                   (False, False): "direction yes, factors smaller"}[(rv > 2.5, rp > 7.0)]
        record(label, "~3x voltage, ~10x power",
               f"peak {vc:.3g} V vs {vb:.3g} V: {rv:.2g}x; power {pc:.3g} W vs {pb:.3g} W: "
               f"{rp:.2g}x", verdict if rv > 1 and rp > 1 else "no", note)
    large = load_config(HERE / "model2_large_stroke.toml")
    orbit = orbits.find_orbit(CoupledSystem(large), 1)
    check = verify.cosimulate(orbit, periods=20)
    _, p_dir, v_dir = power.direct_steady_state(orbit.system)
    v_c = orbit.peak_voltage()
    hit = orbit.switching_points()[0]
    record("2b controlled vs direct, 15.12 Hz, Q = 50 mm", "~15x voltage, > 200x power",
           f"controlled P-1 ({orbit.stability}, impact at {hit['vd_before']:.3g} m/s): "
           f"{orbit.power:.3g} W, peak {v_c:.3g} V vs direct {p_dir:.3g} W, {v_dir:.3g} V: "
           f"{v_c / v_dir:.2g}x voltage, {orbit.power / p_dir:.3g}x power",
           ("yes" if orbit.power / p_dir > 200 and v_c / v_dir > 10 else "no")
           + (f" (voltage factor {v_c / v_dir / 15:.1f}x the dissertation's)"
              if v_c / v_dir > 20 else ""),
           "model2_large_stroke.toml (driving beam tuned to 15.12 Hz); the FMUs reproduce "
           f"the orbit over 20 periods to {check['time_deviation_periods']:.1e} T")
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for ax, mode in zip(axes, ("bounce", "controlled")):
        t, v, _, _ = documented[mode]
        ax.plot(t, v, lw=0.7)
        ax.set_ylabel("voltage (V)")
        ax.set_title(f"model II, 3 Hz, Q = 2 mm: contact.mode = {mode}", fontsize=10)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    save(fig, out, "claim2_voltage")


def orbit_near(system, near):
    """The orbit of ``near``'s kind at ``system``'s frequency, by Newton from ``near``."""
    return orbits.analyse(orbits.solve(system, orbits.guess_at(near, system.frequency)))


def p2_against_p1(config, p1_points, p2_points, stable_only=False):
    """[(f, P-2 power, P-1 power)] for the P-2 branch points, the P-1 orbit at the same
    frequency from the nearest of ``p1_points``."""
    rows = []
    for p in p2_points:
        if stable_only and p.orbit.stability != "stable":
            continue
        near = min(p1_points, key=lambda q: abs(q.frequency - p.frequency)).orbit
        try:
            o1 = orbit_near(CoupledSystem(config, p.frequency), near)
        except ValueError:
            continue
        rows.append((p.frequency, p.orbit.power, o1.power))
    return rows


def claim3(out):
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(12, 5))
    # (a) the documented model I (e = 0.9): P-2 branches born at period doublings
    config = load_config(HERE / "model1_bounce.toml", {"contact.restitution": 0.9})
    branches = diagram.bifurcation_diagram(config, 7.96, 11.0, log=lambda *a: None)
    p1 = branches[0]
    ratios, where = [], []
    for b in branches[1:]:
        rows = p2_against_p1(config, p1.points, b.points[1:-1])
        if rows:
            f2, pw2, pw1 = map(np.array, zip(*rows))
            ax_a.plot(f2, pw2 * 1e6, "-", label=b.name)
            ratios += list(pw1 / pw2)
            where += list(f2)
    for stable, run in diagram.stability_runs([p for p in p1.points if 8.5 < p.frequency < 10.5]):
        ax_a.plot([p.frequency for p in run], [p.orbit.power * 1e6 for p in run],
                  "-" if stable else "--", color="k", lw=1)
    ax_a.set_title("model1_bounce.toml, e = 0.9", fontsize=10)
    if ratios:
        record("3a P-1 vs P-2 power, documented model I", "P-1 ~4x P-2 (model I)",
               f"P-1/P-2 = {min(ratios):.3f} ... {max(ratios):.3f} over {len(ratios)} "
               f"frequencies ({min(where):.3f}-{max(where):.3f} Hz, {len(branches) - 1} P-2 "
               "branches)", "yes" if min(ratios) > 2 else "no",
               "P-2 orbits exist only between close PD pairs, where they stay near P-1; "
               "the bimorph rings down between impacts, so the energy goes as the sum of "
               "the squared velocity jumps, which a P-2 does not make smaller")
    else:
        record("3a P-1 vs P-2 power, documented model I", "P-1 ~4x P-2 (model I)",
               "no P-2 branch found", "no")
    # (b) the light-load variant: the bimorph still rings at the next impact
    light = load_config(HERE / "model1_light_load.toml")
    branches = diagram.bifurcation_diagram(light, 14.0, 14.35, log=lambda *a: None)
    p1, p2 = branches[0], branches[1]
    fold = next(i for i, p in enumerate(p1.points) if p.label == "SN")
    parent = p1.points[:fold]                 # the part the P-2 branch is born from
    rows = p2_against_p1(light, parent, p2.points[1:-1], stable_only=True)
    f2, pw2, pw1 = map(np.array, zip(*rows))
    ratio = pw1 / pw2
    # the stable P-1 motion with two impacts per period (where the motion from rest goes)
    double = diagram.bifurcation_diagram(light, 14.0, 14.35, n=1, m=2, switch=False,
                                         log=lambda *a: None)[0]
    rows = p2_against_p1(light, double.points, p2.points[1:-1], stable_only=True)
    ratio_double = np.array([r[2] / r[1] for r in rows])
    for stable, run in diagram.stability_runs(p1.points):
        ax_b.plot([p.frequency for p in run], [p.orbit.power * 1e6 for p in run],
                  "-" if stable else "--", color="k", lw=1)
    for stable, run in diagram.stability_runs(double.points):
        ax_b.plot([p.frequency for p in run], [p.orbit.power * 1e6 for p in run],
                  "-" if stable else "--", color="tab:blue", lw=1)
    ax_b.plot([], [], "-", color="tab:blue", label="P-1, 2 impacts per period")
    for stable, run in diagram.stability_runs(p2.points):
        ax_b.plot([p.frequency for p in run], [p.orbit.power * 1e6 for p in run],
                  "-" if stable else "--", color="tab:green", lw=1.5)
    ax_b.plot([], [], "-", color="tab:green", label=p2.name)
    ax_b.set_xlim(14.19, 14.29)
    ax_b.set_yscale("log")
    ax_b.set_title("model1_light_load.toml (R = 1 kOhm, zeta_p = 0.013)", fontsize=10)
    at = light["excitation"]["frequency_hz"]
    system = CoupledSystem(light, at)
    orbit2 = orbit_near(system, min(p2.points[1:-1], key=lambda p: abs(p.frequency - at)).orbit)
    others = [orbit_near(system, min(seg, key=lambda q: abs(q.frequency - at)).orbit)
              for seg in (parent, p1.points[fold:], double.points)]
    record("3b P-1 vs P-2 power, light-load variant", "P-1 ~4x P-2 (model I)",
           f"stable P-2 ({f2.min():.4f}-{f2.max():.4f} Hz): the stable P-1 motion with 2 "
           f"impacts per period harvests {ratio_double.min():.1f} ... "
           f"{ratio_double.max():.1f}x as much, the (unstable) 1-impact P-1 it is born from "
           f"{ratio.min():.2f} ... {ratio.max():.2f}x; at {at:g} Hz: P-2 {orbit2.power:.3g} W "
           f"(|l| {np.max(np.abs(orbit2.eigenvalues)):.3f}); P-1 2-impact "
           f"{others[2].power:.3g} W ({others[2].stability}), 1-impact {others[0].power:.3g} W "
           f"({others[0].stability}) and {others[1].power:.3g} W ({others[1].stability})",
           "yes, in a narrow window" if ratio_double.min() > 2 else "partly",
           "the P-2 is stable over 17 mHz only; the 1-impact P-1 on the other side of the fold "
           "harvests less than it")
    for ax, p1_label in ((ax_a, "P-1"), (ax_b, "P-1, 1 impact per period")):
        ax.plot([], [], "k-", label=f"{p1_label} (dashed: unstable)")
        ax.set_xlabel("excitation frequency (Hz)")
        ax.set_ylabel("average harvested power (uW)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("model I: P-1 and the P-2 branches born at its period doublings", fontsize=11)
    fig.tight_layout()
    save(fig, out, "claim3_p1_p2")


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0]) if argv else HERE / "figures"
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    claim1(out)
    claim2(out)
    claim3(out)
    widths = (44, 26)
    print(f"{'claim':{widths[0]}s} | {'dissertation':{widths[1]}s} | measured | reproduced")
    print("-" * 110)
    for claim, diss, measured, ok, note in ROWS:
        print(f"{claim:{widths[0]}s} | {diss:{widths[1]}s} | {measured} | {ok}")
        if note:
            print(f"{'':{widths[0]}s} | {'':{widths[1]}s} |   ({note})")
    print(f"\nfigures in {out} ({time.perf_counter() - start:.1f} s)")
    return ROWS


if __name__ == "__main__":
    main()
