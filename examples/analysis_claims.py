"""The dissertation's claims (docs/design.md, end) measured with piezofmu's analysis and FMUs,
fairly compared.

    python examples/analysis_claims.py [--out DIR]     (default: out/analysis_claims)

Progress goes to stderr, the table to stdout (lines < 100 characters), figures to DIR.

Parameters (all from the example configs in this folder; nothing is fitted):
  * models I/II: examples/model1_bounce.toml, model2_low_frequency.toml,
    model2_light_bimorph.toml (its bimorph at zeta 0.003 on 3.3 kOhm) (lumped driving
    beam m_eq = 0.5 g, k_eq = 1.25 N/m, f_n = 7.96 Hz, zeta = 0.02, a point mass on a spring
    as in the dissertation; PZT-5A/brass bimorph of Erturk and Inman's geometry, lumped with
    their corrected base forcing, f_sc = 120 Hz, zeta = 0.01, R = 33 kOhm; gap 1 mm) and
    model2_large_stroke.toml (the same with k_eq = 4.51 N/m, f_n = 15.12 Hz);
  * model III: examples/model3_pluck.toml (first-mode Euler-Bernoulli beams, e = 0.2,
    two-way electromechanical coupling);
  * claim 3 uses model I with e = 0.9 and examples/model1_light_load.toml.

Fair baselines (issue 12):
  * the directly excited bimorph is the same bimorph at the same base motion, on the
    configured load AND on its own optimal load R_opt (closed form, physics.HarmonicLoad);
  * its lumped model carries Erturk and Inman's (2008) correction of the base forcing
    (mu = 1.566 here), so it agrees with the Euler-Bernoulli bimorph;
  * the impact-driven models are two-way coupled (backward_coupling = true); model III's
    one-way result is shown as an upper bound that violates the energy balance;
  * peak and average are reported separately: "avg" is the mean of v^2/R over a steady
    window, "peak" the largest v^2/R (peak voltage squared over R) in the same window.
    The dissertation's 15.12 Hz figure (">200x") shows output power amplitude, a peak.
"""
import argparse
import sys
import textwrap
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
WIDTH = 96


def progress(message):
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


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


def direct_baselines(system):
    """{'cfg'/'opt': (R (ohm), average power (W), peak power (W), voltage amplitude (V))}
    of the directly excited bimorph of ``system`` on its configured and its optimal load."""
    out = {}
    for key, r in (("cfg", system.piezo.model.electrical.resistance),
                   ("opt", power.optimal_load(system))):
        _, p, v = power.direct_steady_state(system, r)
        out[key] = (r, p, v * v / r, v)
    return out


def ohm(r):
    return f"{r / 1e6:.3g} MOhm" if r >= 1e6 else f"{r / 1e3:.3g} kOhm"


def volts(v):
    return f"{v * 1e3:.3g} mV" if v < 1 else f"{v:.3g} V"


def describe_direct(d):
    return "; ".join(f"on {ohm(r)}: {volts(v)}, avg {p:.3g} W, peak {pk:.3g} W"
                     for r, p, pk, v in (d["cfg"], d["opt"]))


def ratios(avg, peak_power, d):
    """'avg Ax / Bx, peak Cx / Dx' against the configured / the optimal load."""
    return (f"avg {avg / d['cfg'][1]:.3g}x / {avg / d['opt'][1]:.3g}x, peak "
            f"{peak_power / d['cfg'][2]:.3g}x / {peak_power / d['opt'][2]:.3g}x "
            "(direct on the configured / optimal load)")


def delivered_power(orbit):
    """Average power (W) the impacts deliver to the bimorph: sum of its kinetic energy
    jumps 1/2 m_eff (vp+^2 - vp-^2) over nT."""
    m_eff = orbit.system.piezo.model.effective_tip_mass
    return sum(0.5 * m_eff * (sp["vp_after"]**2 - sp["vp_before"]**2)
               for sp in orbit.switching_points()) / orbit.duration


def claim1(out):
    low = {"excitation.frequency_hz": 1.6, "excitation.amplitude_m": 0.02}
    m1 = load_config(HERE / "model1_bounce.toml", low)
    m3 = load_config(HERE / "model3_pluck.toml", low)
    progress("claim 1a: the directly excited bimorph at 1.6 Hz, Q = 20 mm")
    d1, d3 = direct_baselines(CoupledSystem(m1)), direct_baselines(CoupledSystem(m3))
    bare = power.direct_steady_state(CoupledSystem(
        load_config(HERE / "model1_bounce.toml", {**low, "piezo.base_correction": False})))
    worst_v = max(d1["opt"][3], d3["opt"][3])
    worst_p = max(d1["opt"][1], d3["opt"][1])
    record("1a directly excited PEH, 1.6 Hz, Q = 20 mm", "< 1 mV, < 1 nW (average)",
           f"lumped: {describe_direct(d1)}. Euler-Bernoulli: {describe_direct(d3)}",
           f"{'yes' if worst_p < 1e-9 else 'no'} for the power, "
           f"{'yes' if worst_v < 1e-3 else 'no'} for the voltage (optimal load: "
           f"{volts(worst_v)}, {worst_p * 1e9:.3g} nW)",
           f"exact periodic steady state; without the Erturk-Inman correction the lumped "
           f"bimorph gave {bare[2] * 1e3:.3g} mV, {bare[1] * 1e9:.3g} nW on 33 kOhm")
    progress("claim 1b: model III P-1 (two-way and one-way) and model I at 1.6 Hz")
    pluck = orbits.find_orbit(CoupledSystem(m3), 1)
    check = verify.cosimulate(pluck, periods=6)
    one_way = orbits.find_orbit(CoupledSystem(load_config(
        HERE / "model3_pluck.toml", {**low, "piezo.backward_coupling": False})), 1)
    p_i1, impacts, v_i1 = averaged_run(m1)
    r_load = m1["piezo"]["resistance_ohm"]
    peak3 = pluck.peak_voltage()**2 / r_load
    record("1b impact-driven at the same excitation", "orders of magnitude more",
           f"model III P-1 (two-way, {pluck.m} plucks/period, {pluck.stability}): avg "
           f"{pluck.power:.3g} W, peak {peak3:.3g} W = {ratios(pluck.power, peak3, d3)}; "
           f"the plucks deliver {delivered_power(pluck):.3g} W. Model I ({impacts} impacts "
           f"in 10 periods): avg {p_i1:.3g} W, peak {v_i1**2 / r_load:.3g} W = "
           f"{ratios(p_i1, v_i1**2 / r_load, d1)}",
           "yes" if min(pluck.power / d3["opt"][1], p_i1 / d1["opt"][1]) > 100 else "no",
           f"model III orbit reproduced by the FMUs to "
           f"{check['time_deviation_periods']:.1e} T. One-way model III (the dissertation's "
           f"simplification): {one_way.power:.3g} W harvested while the plucks deliver "
           f"{delivered_power(one_way):.3g} W: an upper bound that violates the energy "
           "balance, not used")
    progress("claim 1c: model I P-1 at 7.96 Hz")
    m1r = load_config(HERE / "model1_bounce.toml")
    o = orbits.find_orbit(CoupledSystem(m1r, 7.96), 1)
    dr = direct_baselines(o.system)
    peak1 = o.peak_voltage()**2 / r_load
    record("1c model I P-1 at 7.96 Hz, Q = 2 mm", "(impact-driven >> direct)",
           f"avg {o.power:.3g} W, peak {peak1:.3g} W = {ratios(o.power, peak1, dr)}; "
           f"direct {describe_direct(dr)}",
           "yes" if o.power / dr["opt"][1] > 100 else "no")
    progress("claim 1: figure (P-1 branch of model I)")
    branches = diagram.bifurcation_diagram(m1r, 7.96, 14.0, switch=False, log=lambda *a: None)
    down = diagram.bifurcation_diagram(m1r, 7.96, 5.0, switch=False, log=lambda *a: None)
    fig, ax = plt.subplots(figsize=(8, 5))
    for b in branches + down:
        for stable, run in diagram.stability_runs(b.points):
            ax.semilogy([p.frequency for p in run], [p.orbit.power for p in run],
                        "-" if stable else "--", color="tab:blue")
    grid = np.linspace(1.0, 14.0, 200)
    for cfg, style, q in ((m1r, "-", "2"), (m1, ":", "20")):
        systems = [CoupledSystem(cfg, f) for f in grid]       # once: both curves use them
        ax.semilogy(grid, [power.direct_power(s) for s in systems], style,
                    color="0.4", label=f"directly excited bimorph, Q = {q} mm, 33 kOhm")
        ax.semilogy(grid, [power.direct_power(s, power.optimal_load(s)) for s in systems],
                    style, color="tab:red", label=f"the same on its optimal load, Q = {q} mm")
    ax.semilogy([1.6], [p_i1], "o", color="tab:orange", label="model I, 1.6 Hz, Q = 20 mm")
    ax.semilogy([1.6], [pluck.power], "s", color="tab:green",
                label="model III P-1 (two-way), 1.6 Hz, Q = 20 mm")
    ax.plot([], [], "-", color="tab:blue", label="model I P-1 orbits, Q = 2 mm (stable)")
    ax.plot([], [], "--", color="tab:blue", label="(unstable)")
    ax.set_xlabel("excitation frequency (Hz)")
    ax.set_ylabel("average harvested power (W)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    save(fig, out, "claim1_power")


def _window(result, start):
    """(t, v, peak |v| (V), average power (W), peak power (W)) over t >= start."""
    t = result.time
    v = result.timeseries["piezo.voltage"]
    e = result.timeseries["piezo.energy"]
    keep = t >= start
    peak_v = float(np.max(np.abs(v[keep])))
    return (t, v, peak_v, float((e[-1] - e[keep][0]) / (t[-1] - t[keep][0])),
            peak_v**2 / result.config["piezo"]["resistance_ohm"])


def controller_gain(name):
    """{mode: _window(...)} over the last 2 s of 4 s of FMU co-simulation of the example
    ``name``, with and without the controller."""
    return {mode: _window(simulate(load_config(HERE / name, {"contact.mode": mode})), 2.0)
            for mode in ("controlled", "bounce")}


def claim2(out):
    progress("claim 2a: model II with and without the controller, 3 Hz (FMU co-simulation)")
    documented = controller_gain("model2_low_frequency.toml")
    progress("claim 2a': the same with a lightly damped bimorph")
    for label, runs, note in (
            ("2a controlled vs uncontrolled (3 Hz, Q = 2 mm)", documented,
             "FMU co-simulation, every figure over the last 2 s of 4 s"),
            ("2a' the same, bimorph zeta 0.003 on 3.3 kOhm (model2_light_bimorph.toml)",
             controller_gain("model2_light_bimorph.toml"),
             "a lightly damped bimorph rings longer after the one controlled impact")):
        (_, _, vc, pc, kc), (_, _, vb, pb, kb) = runs["controlled"], runs["bounce"]
        rv, rp = vc / vb, pc / pb
        verdict = {(True, True): "yes", (False, True): "power yes, voltage factor smaller",
                   (True, False): "voltage yes, power factor smaller",
                   (False, False): "direction yes, factors smaller"}[(rv > 2.5, rp > 7.0)]
        record(label, "~3x voltage, ~10x power",
               f"peak voltage {vc:.3g} V vs {vb:.3g} V: {rv:.2g}x; avg power {pc:.3g} W vs "
               f"{pb:.3g} W: {rp:.2g}x; peak power {kc:.3g} W vs {kb:.3g} W: {kc / kb:.2g}x",
               verdict if rv > 1 and rp > 1 else "no", note)
    progress("claim 2b: model II re-tuned to 15.12 Hz, Q = 50 mm (orbit and FMUs)")
    large = load_config(HERE / "model2_large_stroke.toml")
    orbit = orbits.find_orbit(CoupledSystem(large), 1)
    check = verify.cosimulate(orbit, periods=20)
    d = direct_baselines(orbit.system)
    v_c = orbit.peak_voltage()
    peak = v_c**2 / large["piezo"]["resistance_ohm"]
    hit = orbit.switching_points()[0]
    record("2b controlled vs direct, 15.12 Hz, Q = 50 mm",
           "~15x voltage, > 200x power (the figure: output power amplitude, a peak)",
           f"controlled P-1 ({orbit.stability}, impact at {hit['vd_before']:.3g} m/s): avg "
           f"{orbit.power:.3g} W, peak {peak:.3g} W, {v_c:.3g} V = {ratios(orbit.power, peak, d)}"
           f"; voltage {v_c / d['cfg'][3]:.2g}x / {v_c / d['opt'][3]:.2g}x; direct "
           f"{describe_direct(d)}",
           "yes" if peak / d["opt"][2] > 200 and v_c / d["opt"][3] > 10 else
           f"peak power yes on the configured load ({peak / d['cfg'][2]:.3g}x), not on the "
           f"optimal one ({peak / d['opt'][2]:.3g}x); voltage "
           f"{'yes' if v_c / d['cfg'][3] > 10 else 'no'} / "
           f"{'yes' if v_c / d['opt'][3] > 10 else 'no'}" if peak / d["cfg"][2] > 200 else "no",
           "model2_large_stroke.toml (driving beam tuned to 15.12 Hz); the FMUs reproduce "
           f"the orbit over 20 periods to {check['time_deviation_periods']:.1e} T")
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for ax, mode in zip(axes, ("bounce", "controlled")):
        t, v = documented[mode][:2]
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


def p2_against_p1(p1_points, p2_points, stable_only=False):
    """[(f, P-2 power, P-1 power)] for the P-2 branch points, the P-1 orbit at the same
    frequency from the nearest of ``p1_points`` (on the P-2 point's own system)."""
    rows = []
    for p in p2_points:
        if stable_only and p.orbit.stability != "stable":
            continue
        near = min(p1_points, key=lambda q: abs(q.frequency - p.frequency)).orbit
        try:
            o1 = orbit_near(p.orbit.system, near)
        except ValueError:
            continue
        rows.append((p.frequency, p.orbit.power, o1.power))
    return rows


def claim3(out):
    progress("claim 3: P-1 against the P-2 branches (continuation, branch switching)")
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(12, 5))
    # (a) the documented model I (e = 0.9): P-2 branches born at period doublings
    config = load_config(HERE / "model1_bounce.toml", {"contact.restitution": 0.9})
    branches = diagram.bifurcation_diagram(config, 7.96, 11.0, log=lambda *a: None)
    p1 = branches[0]
    ratios, where = [], []
    for b in branches[1:]:
        rows = p2_against_p1(p1.points, b.points[1:-1])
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
    rows = p2_against_p1(parent, p2.points[1:-1], stable_only=True)
    f2, pw2, pw1 = map(np.array, zip(*rows))
    ratio = pw1 / pw2
    # the stable P-1 motion with two impacts per period (where the motion from rest goes)
    double = diagram.bifurcation_diagram(light, 14.0, 14.35, n=1, m=2, switch=False,
                                         log=lambda *a: None)[0]
    rows = p2_against_p1(double.points, p2.points[1:-1], stable_only=True)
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


def print_table(rows, stream=sys.stdout):
    """One block per claim, wrapped to WIDTH characters."""
    def block(label, text):
        return textwrap.fill(text, WIDTH, initial_indent=f"   {label:<14}",
                             subsequent_indent=" " * 17)
    print("=" * WIDTH, file=stream)
    for claim, diss, measured, ok, note in rows:
        print(claim, file=stream)
        for label, text in (("dissertation", diss), ("measured", measured),
                            ("reproduced", ok), ("note", note)):
            if text:
                print(block(label, text), file=stream)
        print("-" * WIDTH, file=stream)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out") / "analysis_claims",
                        help="folder for the figures (default: out/analysis_claims)")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    args.out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    ROWS.clear()
    claim1(args.out)
    claim2(args.out)
    claim3(args.out)
    print_table(ROWS)
    progress(f"figures in {args.out} ({time.perf_counter() - start:.1f} s)")
    return ROWS


if __name__ == "__main__":
    main()
