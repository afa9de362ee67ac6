"""Periodic orbits, stability, bifurcations and power (piezofmu.analysis) against the FMU
co-simulation, the exact event-driven simulation and a closed form.

Parameters: the model I example (examples/model1_bounce.toml, e = 0.6) unless said; the
period-doubling tests raise the restitution to e = 0.9, where the P-1 branch of model I
loses stability at a PD point near 8.672 Hz (and regains it at 8.777 Hz).
"""
import argparse
import copy
import csv
import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from piezofmu.cli import analysis as cli_analysis
from piezofmu.analysis import continuation, diagram, orbits, power, stability, verify
from piezofmu.analysis.orbits import InadmissibleOrbit
from piezofmu.analysis.system import CoupledSystem
from piezofmu.analysis.trajectory import EventSimulation
from piezofmu.run.config import load_config, validate

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
MODEL1 = EXAMPLES / "model1_bounce.toml"


@pytest.fixture(scope="module")
def model1():
    return load_config(MODEL1)


@pytest.fixture(scope="module")
def orbit_796(model1):
    return orbits.find_orbit(CoupledSystem(model1, 7.96), 1)


@pytest.fixture(scope="module")
def pd_case():
    """(config, PD orbit, P-2 orbit at 8.72 Hz, P-2 orbit where branch switching landed)
    for model I with e = 0.9."""
    config = load_config(MODEL1, {"contact.restitution": 0.9})
    start = orbits.find_orbit(CoupledSystem(config, 8.5), 1)
    branch = continuation.continue_orbit(config, start, 8.75, max_points=200)
    pds = [p for p in branch.points if p.label == "PD"]
    assert pds, "no PD located between 8.5 and 8.75 Hz"
    pd = pds[0].orbit
    found = continuation.switch_period_doubling(config, pd)
    assert found is not None, "branch switching found no P-2 orbit"
    p2, cont, direction = found
    p2_branch = cont.run(p2, 8.72, f_range=(8.6, 8.72), direction=direction)
    end = p2_branch.points[-1]
    assert end.label == "end" and end.frequency == pytest.approx(8.72, rel=1e-12)
    return config, pd, end.orbit, p2


def _relative(a, b):
    return abs(a - b) / max(abs(b), 1e-300)


# --- the attractor of the FMU co-simulation ---------------------------------------------
def test_stable_p1_orbit_is_the_cosimulation_attractor(orbit_796, fmu_dir):
    orbit = orbit_796
    assert orbit.admissible and orbit.stability == "stable"
    assert np.max(np.abs(orbit.eigenvalues)) < 0.5
    # start the FMUs 1 % off the orbit (tip velocities, voltage) and run 30 periods
    report = verify.cosimulate(orbit, periods=30, fmu_dir=fmu_dir, perturbation=1e-2,
                               last_periods=3)
    assert report["error"] is None
    assert report["impacts"] == report["expected_impacts"] == 30
    ref = orbit.switching_points()[0]
    period = orbit.system.period
    first = report["result"].impacts[0]
    assert _relative(first["vd_after"], ref["vd_after"]) > 1e-4     # it did start off
    for impact in report["result"].impacts[-3:]:
        assert abs((impact["t"] - ref["t"]) / period - round((impact["t"] - ref["t"]) / period)) \
            < 1e-6
        assert _relative(impact["vd_after"], ref["vd_after"]) < 1e-6
        assert _relative(impact["vp_after"], ref["vp_after"]) < 1e-6
        assert _relative(impact["z"], ref["z"]) < 1e-6 or abs(impact["z"] - ref["z"]) < 1e-12


@pytest.mark.parametrize("example, frequency, m", [
    ("../tests/data/model2_resonance.toml", 7.96, 1),
    ("model2_low_frequency.toml", 3.0, 1),    # engages once a cycle on the wrong side
    ("model2_large_stroke.toml", 15.12, 1),
    ("model3_pluck.toml", 3.3, 2)])
def test_models_ii_and_iii_orbits_reproduced_by_the_fmus(example, frequency, m, fmu_dir):
    config = load_config(EXAMPLES / example)
    orbit = orbits.find_orbit(CoupledSystem(config, frequency), 1)
    assert orbit.m == m and orbit.admissible and orbit.stability == "stable"
    if m == 2:
        assert sorted(orbit.directions) == [-1.0, 1.0]      # one pluck each way
    report = verify.cosimulate(orbit, periods=10, fmu_dir=fmu_dir)
    assert report["impacts"] == report["expected_impacts"]
    assert report["time_deviation_periods"] < 1e-8
    assert report["velocity_deviation_relative"] < 1e-8


def test_newton_scales_do_not_shrink_with_a_zero_voltage_guess(orbit_796):
    """A guess whose impacts see no voltage (bimorph at rest) keeps the electric rows'
    weight at the open-circuit voltage of a bimorph displacement, not 1e-12 V (which made
    Newton stall at the rounding floor, 'line search failed' with |F| ~ 1e-13)."""
    system = orbit_796.system
    states = np.array(orbit_796.after, dtype=float)[:, :5]
    states[:, 4] = 0.0
    unknown, residual = orbits.scales(system, 1, states)
    el = system.piezo.model.electrical
    floor = abs(el.theta) * unknown[1 + 2] / el.capacitance
    assert unknown[1 + 4] >= floor > 1e-3 and residual[1 + 4] == unknown[1 + 4]


# --- multipliers against measured contraction -------------------------------------------
def test_largest_multiplier_is_the_contraction_rate(model1, fmu_dir):
    orbit = orbits.find_orbit(CoupledSystem(model1, 10.0), 1)
    lead, second = orbit.eigenvalues[0], orbit.eigenvalues[1]
    assert abs(lead.imag) < 1e-12 and abs(second) < 0.5 * abs(lead)   # a real dominant one
    s, t0 = orbit.system, orbit.times[0]
    y = orbit.after[0].copy()
    y[1] += 1e-4 * abs(y[1])
    y[3] -= 1e-4 * abs(y[3])
    run = EventSimulation(s).run(y, t0, t0 + 14 * s.period)
    dt = np.array([i["t"] - t0 - (k + 1) * s.period for k, i in enumerate(run.impacts)])
    ratios = dt[1:] / dt[:-1]
    measured = float(np.median(ratios[5:12]))
    assert measured == pytest.approx(lead.real, abs=2e-3)
    # the same through the FMUs (started at t = T from the orbit, perturbed)
    report = verify.cosimulate(orbit, periods=12, fmu_dir=fmu_dir, perturbation=1e-3)
    ref = orbit.switching_points()[0]["vd_after"]
    dv = np.array([i["vd_after"] - ref for i in report["result"].impacts])
    assert float(np.median(dv[5:11] / dv[4:10])) == pytest.approx(lead.real, abs=5e-3)


# --- closed form: a forced oscillator on a rigid stop ------------------------------------
def _shaw_holmes(m, k, zeta, amplitude, frequency, stop, r, n=1):
    """P-n impact orbits of m x'' + c (x' - zb') + k (x - zb) = 0, zb = Q sin(W t), on a
    rigid stop at x = d with restitution r (Shaw and Holmes 1983), derived independently:

    x = x_p + exp(-zeta w s)(C1 cos wd s + C2 sin wd s), s = t - t0, after an impact at t0
    with x(t0) = d, x'(t0+) = -r u. Periodicity x(t0 + nT) = d, x'(t0 + nT-) = u gives
    C2 = kappa C1 with kappa = (1 - a cos)/(a sin) (a = exp(-zeta w nT)), u = V + l2 C1 and
    u = -(V + (wd kappa - zeta w) C1)/r, with X = x_p(t0) = P sin(theta),
    V = x_p'(t0) = P W cos(theta), C1 = d - X. Eliminating u:
    P W (1 + 1/r) cos(theta) - beta P sin(theta) = -beta d, one sinusoid in theta.
    Returns [(t0 mod T, u)] for both roots."""
    w_exc = 2 * math.pi * frequency
    c = 2 * zeta * math.sqrt(k * m)
    w = math.sqrt(k / m)
    wd = w * math.sqrt(1 - zeta**2)
    h = amplitude * (k + 1j * c * w_exc) / (k - m * w_exc**2 + 1j * c * w_exc)
    p, arg = abs(h), math.atan2(h.imag, h.real)
    tau = n / frequency
    a = math.exp(-zeta * w * tau)
    co, si = math.cos(wd * tau), math.sin(wd * tau)
    kappa = (1 - a * co) / (a * si)
    l2 = a * ((wd * kappa - zeta * w) * co - (wd + zeta * w * kappa) * si)
    beta = l2 + (wd * kappa - zeta * w) / r
    big_a, big_b, big_d = p * w_exc * (1 + 1 / r), -beta * p, -beta * stop
    radius, psi = math.hypot(big_a, big_b), math.atan2(big_b, big_a)
    out = []
    for sign in (1.0, -1.0):
        theta = psi + sign * math.acos(big_d / radius)
        x, v = p * math.sin(theta), p * w_exc * math.cos(theta)
        out.append((((theta - arg) / w_exc) % (1 / frequency), v + l2 * (stop - x)))
    return out


@pytest.mark.parametrize("frequency, restitution", [(7.96, 0.8), (7.0, 0.6)])
def test_rigid_stop_limit_matches_shaw_holmes(model1, frequency, restitution):
    raw = copy.deepcopy(model1)
    scale = 1e7     # the bimorph 1e7 times heavier and stiffer: a rigid stop at the gap
    raw["piezo"] = {"model": "lumped", "parameters_from": "values", "mass_kg": 2e-3 * scale,
                    "stiffness_n_per_m": 1.14e3 * scale, "damping_ratio": 0.01,
                    "coupling_n_per_v": -4e-3, "capacitance_f": 3e-8,
                    "resistance_ohm": 33e3, "base_excited": False, "backward_coupling": True}
    raw["contact"]["restitution"] = restitution
    config = validate(raw)
    orbit = orbits.find_orbit(CoupledSystem(config, frequency), 1)
    d = config["driving_beam"]
    roots = _shaw_holmes(d["mass_kg"], d["stiffness_n_per_m"], d["damping_ratio"],
                         config["excitation"]["amplitude_m"], frequency,
                         config["contact"]["gap_m"], restitution)
    t0, u = [r for r in roots if r[1] > 0.0][0]          # the impacting root
    sp = orbit.switching_points()[0]
    period = 1.0 / frequency
    assert abs((sp["t"] % period) - t0) / period < 1e-8
    assert sp["vd_before"] == pytest.approx(u, rel=1e-6)
    assert sp["vd_after"] == pytest.approx(-restitution * u, rel=1e-6)


# --- period doubling and branch switching -----------------------------------------------
def test_period_doubling_and_the_p2_attractor(pd_case, fmu_dir):
    config, pd, p2, _ = pd_case
    # at the located PD point one multiplier is -1
    assert np.min(np.abs(pd.eigenvalues + 1.0)) < 1e-6
    assert pd.frequency == pytest.approx(8.672, abs=2e-3)
    assert p2.n == 2 and p2.m == 2 and p2.stability == "stable" and p2.admissible
    assert continuation.halves_distance(p2) > 1e-2
    # just past it the P-1 orbit is unstable ...
    s = p2.system
    p1 = orbits.find_orbit(s, 1, guess=orbits.guess_at(pd, 8.72))
    assert np.max(np.abs(p1.eigenvalues)) > 1.0
    # ... and the exact simulation from it, nudged, settles on the P-2 orbit
    y = p1.after[0].copy()
    y[1] *= 1.0 + 1e-6
    run = EventSimulation(s).run(y, p1.times[0], p1.times[0] + 400 * s.period)
    ref = p2.switching_points()
    span = p2.duration
    for impact in run.impacts[-4:]:
        k = int(np.argmin([abs(((impact["t"] - r["t"]) / span + 0.5) % 1.0 - 0.5) for r in ref]))
        assert abs(((impact["t"] - ref[k]["t"]) / span + 0.5) % 1.0 - 0.5) * 2 < 1e-8
        assert _relative(impact["vd_after"], ref[k]["vd_after"]) < 1e-6
        assert _relative(impact["vp_after"], ref[k]["vp_after"]) < 1e-6
    # and the FMUs started near the P-2 orbit stay on it
    # (|multiplier| 0.82 per two periods: 80 periods shrink a 1e-5 offset below 1e-8)
    report = verify.cosimulate(p2, periods=80, fmu_dir=fmu_dir, perturbation=1e-5,
                               last_periods=4)
    assert report["last"]["impacts"] == 4
    assert report["last"]["time_deviation_periods"] < 1e-6
    assert report["last"]["velocity_deviation_relative"] < 1e-6


def test_the_p2_branch_starts_with_the_power_of_the_p1_orbit_at_the_pd(pd_case):
    """Branch switching lands on the P-2 orbit born at the PD: within 1e-3 Hz of it, that
    orbit is the P-1 orbit traversed twice up to the perturbation, so it harvests the
    same power (to first order in the distance); by 8.72 Hz the two differ."""
    _, pd, p2_end, p2_start = pd_case
    assert abs(p2_start.frequency - pd.frequency) < 1e-3
    assert abs(p2_start.power / pd.power - 1.0) < 5e-3
    assert abs(p2_end.power / pd.power - 1.0) > 2e-2


def test_light_load_p2_harvests_less_than_the_p1_motions():
    """docs/design.md's claim 3 where it holds (examples/model1_light_load.toml): the stable P-2
    orbit born at the PD near 14.2106 Hz harvests, at 14.227 Hz, about a quarter of the
    1-impact P-1 orbit it was born from (unstable there), 4.09 uW against 17.2 uW, and a
    tenth of the stable 2-impact P-1 motion, 40.1 uW."""
    config = load_config(EXAMPLES / "model1_light_load.toml")
    start = orbits.find_orbit(CoupledSystem(config, 14.0), 1)
    branch = continuation.continue_orbit(config, start, 14.227, max_points=100)
    pd = next(p for p in branch.points if p.label == "PD").orbit
    p1 = branch.points[-1].orbit
    assert branch.points[-1].label == "end" and p1.frequency == pytest.approx(14.227)
    p2, cont, direction = continuation.switch_period_doubling(config, pd)
    end = cont.run(p2, 14.227, f_range=(pd.frequency, 14.227), direction=direction).points[-1]
    assert end.label == "end" and end.frequency == pytest.approx(14.227)
    assert end.orbit.stability == "stable" and p1.stability == "unstable"
    assert end.orbit.admissible and p1.admissible
    assert 3.5 < p1.power / end.orbit.power < 5.0
    # the stable P-1 motion with two impacts per period, where the run from rest goes,
    # coexists with the P-2 and harvests about ten times as much
    double = orbits.find_orbit(end.orbit.system, 1, 2)
    assert double.stability == "stable" and double.admissible
    assert 8.0 < double.power / end.orbit.power < 12.0


def _power_after(config, settle, span):
    """Average harvested power (W) over [settle, settle + span] s of the exact event-driven
    run from rest."""
    s = CoupledSystem(config)
    sim = EventSimulation(s)
    first = sim.run(s.from_tips(0, 0, 0, 0, 0, 0), 0.0, settle)
    return sim.run(first.y_end, settle, settle + span, state=first.state).energy / span


@pytest.mark.parametrize("overrides, factor", [({}, 4.0),
                                               ({"piezo.damping_ratio": 0.003,
                                                 "piezo.resistance_ohm": 3.3e3}, 8.0)])
def test_the_controller_multiplies_the_power_at_3_hz(overrides, factor):
    """docs/design.md's claim 2 (examples/model2_low_frequency.toml, the demo's config): one
    controlled impact per cycle instead of bounce, chatter and stick harvests several
    times the power (5.1x; 11x with a lightly damped bimorph)."""
    power = {mode: _power_after(load_config(EXAMPLES / "model2_low_frequency.toml",
                                            dict(overrides, **{"contact.mode": mode})),
                                2.0, 2.0)
             for mode in ("controlled", "bounce")}
    assert power["controlled"] > factor * power["bounce"]


def test_controlled_large_stroke_orbit_beats_the_directly_excited_bimorph():
    """docs/design.md's claim at 15.12 Hz, Q = 5 cm (examples/model2_large_stroke.toml),
    fairly compared: the bimorph on the shaker on its own optimal load (R_opt, closed form,
    better than the configured load), Erturk-Inman-corrected forcing. The controlled P-1
    orbit still harvests over 10x its average power (measured 33x; 116x against the
    configured 33 kOhm), and its peak voltage exceeds the bimorph's amplitude on either load."""
    config = load_config(EXAMPLES / "model2_large_stroke.toml")
    orbit = orbits.find_orbit(CoupledSystem(config), 1)
    r_opt = power.optimal_load(orbit.system)
    _, p_cfg, v_cfg = power.direct_steady_state(orbit.system)
    _, p_opt, v_opt = power.direct_steady_state(orbit.system, r_opt)
    assert orbit.stability == "stable" and orbit.m == 1
    assert p_opt > p_cfg and orbit.power / p_opt > 10.0
    assert orbit.peak_voltage() > max(v_cfg, v_opt)


def test_an_impact_at_zero_approach_speed_has_no_multipliers(orbit_796):
    """At grazing (h f- = 0) the saltation matrix is infinite: the orbit is marked so, with
    NaN multipliers, and continuation treats it as a point it cannot pass (it used to end
    in numpy's LinAlgError on the P-2 branches of model I with e = 0.9, gap 4 mm)."""
    orbit = copy.copy(orbit_796)
    before = np.array(orbit_796.before)
    before[0] = 0.0           # at rest: g' = h f- = 0 exactly
    assert orbit.system.gap_rate(before[0]) == 0.0
    orbit.before = before
    stability.attach(orbit)
    assert orbit.stability == stability.GRAZING
    assert np.all(np.isnan(orbit.eigenvalues))


def test_stability_runs_split_at_the_located_bifurcation_point():
    """Solid/dashed runs of a diagram change at the PD point itself, not at the next
    sampled point (which drew an unstable stretch as stable)."""
    def point(f, modulus, label=""):
        return SimpleNamespace(frequency=f, label=label,
                               orbit=SimpleNamespace(eigenvalues=np.array([modulus])))
    points = [point(1.0, 0.5), point(2.0, 0.9), point(2.5, 1.0 - 1e-9, "PD"),
              point(4.0, 1.5), point(5.0, 1.8)]
    runs = [(stable, [p.frequency for p in run]) for stable, run in diagram.stability_runs(points)]
    assert runs == [(True, [1.0, 2.0, 2.5]), (False, [2.5, 4.0, 5.0])]


# --- admissibility ----------------------------------------------------------------------
@pytest.mark.parametrize("frequency, reason", [(6.0, "gap negative"), (7.0, "grazing")])
def test_inadmissible_solutions_are_rejected(model1, frequency, reason):
    with pytest.raises(InadmissibleOrbit) as info:
        orbits.find_orbit(CoupledSystem(model1, frequency), 1)
    assert reason in info.value.reason
    assert isinstance(info.value, ValueError)
    assert info.value.orbit is not None and info.value.orbit.admissible is False


def test_continuation_stops_at_the_grazing_point(model1, orbit_796):
    branch = continuation.continue_orbit(model1, orbit_796, 6.0, max_points=200)
    last = branch.points[-1]
    assert last.label == "grazing" and "grazing" in branch.end_reason
    assert abs(last.orbit.margins["gap"]) < 1e-9
    assert 6.0 < last.frequency < 7.96
    assert all(p.orbit.admissible for p in branch.points[:-1])


# --- power ------------------------------------------------------------------------------
def test_orbit_power_is_the_energy_per_period_of_the_simulation(orbit_796):
    s = orbit_796.system
    t0 = orbit_796.times[0]
    run = EventSimulation(s).run(orbit_796.after[0], t0, t0 + 5 * s.period)
    assert run.energy / (5 * s.period) == pytest.approx(orbit_796.power, rel=1e-9)


def test_direct_power_matches_the_bimorph_fmu(fmu_dir):
    from piezofmu.studies import direct
    config = load_config(MODEL1, {"excitation.frequency_hz": 100.0,
                                  "excitation.amplitude_m": 1e-5})
    s = CoupledSystem(config)
    _, average, amplitude = power.direct_steady_state(s)
    run = direct.run(fmu_dir / "PiezoBimorph.fmu", 100.0, 1e-5, 33e3, periods=400,
                     samples_per_period=50, parameters={"damping_ratio": 0.01})
    assert run["average_power_w"] == pytest.approx(average, rel=1e-3)
    assert run["voltage_amplitude_v"] == pytest.approx(amplitude, rel=1e-2)


# --- CLI --------------------------------------------------------------------------------
def test_periodic_command(tmp_path, capsys, fmu_dir):
    out = tmp_path / "orbit.json"
    code = cli_analysis.main(["periodic", str(MODEL1), "--frequency", "7.96", "--json",
                              str(out), "--verify", "--verify-periods", "5",
                              "--fmu-dir", str(fmu_dir)])
    text = capsys.readouterr().out
    assert code == 0
    assert "stable" in text and "average power" in text and "co-simulation" in text
    data = json.loads(out.read_text())
    assert data["period"] == 1 and data["impacts"] == 1 and data["admissible"]
    assert data["verify"]["time_deviation_periods"] < 1e-8
    assert data["average_power_w"] > 1e-6 and data["direct_power_w"] < 1e-6


def test_bifurcation_command(tmp_path, capsys):
    out = tmp_path / "bif"
    code = cli_analysis.main(["bifurcation", str(MODEL1), "--from", "7.96", "--to", "8.4",
                              "--out", str(out), "--max-points", "80"])
    assert code == 0
    rows = list(csv.DictReader(open(out / "branches.csv")))
    assert len(rows) > 5
    freqs = [float(r["frequency_hz"]) for r in rows]
    assert min(freqs) == pytest.approx(7.96) and max(freqs) == pytest.approx(8.4)
    assert rows[-1]["point"] == "end" and rows[-1]["stability"] in ("stable", "unstable")
    for key in ("eigenvalues", "stability", "bifurcation", "point", "power_w",
                "direct_power_w", "direct_power_optimal_load_w", "t1_s",
                "vd_after1_m_per_s", "vp_after1_m_per_s", "z1_m"):
        assert key in rows[0]
    for name in ("switching.png", "switching.svg", "power.png", "power.svg"):
        assert (out / name).stat().st_size > 1000
    assert "P-1 #1" in capsys.readouterr().out


@pytest.mark.parametrize("argv", [
    ["periodic", str(MODEL1), "--frequency", "0"],
    ["periodic", "missing.toml", "--frequency", "8"],
    ["periodic", str(MODEL1), "--frequency", "7.0"],                 # no admissible orbit
    ["periodic", str(MODEL1), "--frequency", "8", "--set", "contact.bogus=1"],
    ["periodic", str(MODEL1), "--frequency", "7.96", "--period", "2"],  # it is P-1 there
    ["bifurcation", str(MODEL1), "--from", "8", "--to", "8"],
])
def test_bad_input_exits_2_with_one_line(argv, capsys, tmp_path):
    code = cli_analysis.main(argv + (["--out", str(tmp_path)] if argv[0] == "bifurcation"
                                     else []))
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("piezofmu: error:")
    assert "Traceback" not in err


def test_add_commands_registers_both():
    parser = argparse.ArgumentParser()
    cli_analysis.add_commands(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["periodic", "x.toml", "--frequency", "3", "--period", "2"])
    assert args.frequency == 3.0 and args.period == 2 and callable(args.run)
    args = parser.parse_args(["bifurcation", "x.toml", "--from", "3", "--to", "4"])
    assert (args.f_from, args.f_to) == (3.0, 4.0)


def test_main_cli_runs_the_analysis_commands(tmp_path, capsys):
    from piezofmu import cli
    code = cli.main(["periodic", str(MODEL1), "--frequency", "7.96", "--set",
                     "contact.restitution=0.7", "--json", str(tmp_path / "o.json")])
    assert code == 0 and "P-1 orbit" in capsys.readouterr().out
    assert cli.main(["periodic", str(MODEL1), "--frequency", "7.0"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_saltation_is_the_finite_difference_jacobian(orbit_796):
    """The stroboscopic Jacobian from saltation matrices equals finite differences of the
    exact event-driven simulation over one period."""
    s, orbit = orbit_796.system, orbit_796
    t0 = orbit.times[0]
    sim = EventSimulation(s)
    base = orbit.after[0]
    scale = np.array([1e-3, 1e-1, 1e-6, 1e-1, 1e-1])
    jac = np.zeros((5, 5))
    for i in range(5):
        cols = []
        for sign in (1.0, -1.0):
            y = base.copy()
            y[i] += sign * 1e-6 * scale[i]
            run = sim.run(y, t0, t0 + s.period + 1e-3)
            cols.append(s.flow(run.y_end, -1e-3)[:5])
        jac[:, i] = (cols[0] - cols[1]) / (2e-6 * scale[i])
    analytic = stability.monodromy(orbit)[:5, :5]
    assert np.allclose(jac * scale[None, :] / scale[:, None],
                       analytic * scale[None, :] / scale[:, None], atol=1e-5)
