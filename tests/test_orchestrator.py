"""The master algorithm (``piezofmu.cosim.master``) through the real FMUs.

Impact laws (momentum, Newton restitution), the unilateral gap, the energy balance of the
coupled system, impact times against an independent solution (scipy ``solve_ivp`` with
events and restitution restarts), chatter ending in stick and release at zero contact force,
the controlled and pluck modes, failures mid-run (an extra FMU that errors, the CLI) and a
master coupling two FMUs of the user's choice.

Sign conventions: g = piezo.z - driving.z + gap_m (the driving tip rests gap_m below the
piezo tip; the dissertation's "- delta" is a typo); the sticking force lambda > 0 is compressive
(it pushes the piezo tip up and the driving tip down).
"""
import csv
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from records import rows
from solve_ivp_reference import impact_times, lumped_parameters

from piezofmu.analysis.system import CoupledSystem
from piezofmu.analysis.trajectory import EventSimulation, first_crossing
from piezofmu.run.config import load_config
from piezofmu.cosim.instance import FmuError, FmuInstance
from piezofmu.cosim.master import Master, Settings
from piezofmu.cosim.record import Recorder
from piezofmu.run.wiring import build_models, fmu_parameters
from piezofmu.run.simulation import simulate

ROOT = Path(__file__).resolve().parent.parent
BOUNCE = ROOT / "examples" / "model1_bounce.toml"
CONTROLLED = ROOT / "tests" / "data" / "model2_resonance.toml"
PLUCK = ROOT / "examples" / "model3_pluck.toml"

#: model I with many impacts and no sticking (22 impacts in 1 s)
MANY = {"excitation.frequency_hz": 6.0, "excitation.amplitude_m": 0.003,
        "simulation.stop_time_s": 1.0}
#: model I with a soft, heavy driving beam at low frequency: chatter that ends in sticking
CHATTER = {"excitation.amplitude_m": 0.01, "excitation.frequency_hz": 4.0,
           "driving_beam.mass_kg": 0.002, "driving_beam.stiffness_n_per_m": 5.0,
           "contact.restitution": 0.5, "simulation.stop_time_s": 1.0}
#: model I with the bimorph given by lumped values (known m, k, theta, Cp for the reference)
VALUES = {"piezo.parameters_from": "values", "piezo.mass_kg": 0.002,
          "piezo.stiffness_n_per_m": 1150.0, "piezo.coupling_n_per_v": -0.0023,
          "piezo.capacitance_f": 4.1e-8, "simulation.stop_time_s": 1.0}

GAP_FLOOR = -1e-9      # m
ROUNDING = 1e-12       # relative accuracy of the impact laws


def run(fmu_dir, path, overrides=None):
    config = load_config(path, overrides or {})
    result = simulate(config, fmu_dir=fmu_dir)
    assert result.error is None, result.error
    return config, result


@pytest.fixture(scope="module")
def bounce_run(fmu_dir):
    return run(fmu_dir, BOUNCE, {"simulation.stop_time_s": 1.0})


@pytest.fixture(scope="module")
def many_run(fmu_dir):
    return run(fmu_dir, BOUNCE, MANY)


@pytest.fixture(scope="module")
def chatter_run(fmu_dir):
    return run(fmu_dir, BOUNCE, CHATTER)


@pytest.fixture(scope="module")
def values_runs(fmu_dir):
    """The VALUES config at three output intervals: {interval: (config, result)}."""
    return {dt: run(fmu_dir, BOUNCE, {**VALUES, "simulation.output_interval_s": dt})
            for dt in (5e-4, 1e-3, 2.5e-4)}


@pytest.fixture(scope="module")
def controlled_run(fmu_dir):
    return run(fmu_dir, CONTROLLED, {"simulation.stop_time_s": 1.5})


@pytest.fixture(scope="module")
def pluck_run(fmu_dir):
    return run(fmu_dir, PLUCK, {"simulation.stop_time_s": 1.5})


def tip_masses(config):
    """(m_d, m_p): lumped driving mass from the config, bimorph m_eq from its geometry."""
    piezo = build_models(config)["piezo"].model
    return config["driving_beam"]["mass_kg"], piezo.effective_tip_mass


def gap(config, row):
    return row["piezo.z"] - row["driving.z"] + config["contact"]["gap_m"]


def stick_times(result):
    return {row["time"] for row in rows(result) if row["event"] == "stick"}


def check_impact_laws(impacts, m_d, m_p, restitution, plastic_times=frozenset()):
    """Momentum and Newton restitution at every impact; returns the worst residuals."""
    worst_momentum = worst_restitution = 0.0
    for k, imp in enumerate(impacts):
        vd0, vp0, vd1, vp1 = (imp[n] for n in ("vd_before", "vp_before", "vd_after",
                                               "vp_after"))
        e = 0.0 if imp["t"] in plastic_times else restitution
        u = vd0 - vp0
        assert u > 0.0, f"impact {k} at t={imp['t']}: no approach speed ({u})"
        p0, p1 = m_d * vd0 + m_p * vp0, m_d * vd1 + m_p * vp1
        momentum = abs(p1 - p0) / (m_d * abs(vd0) + m_p * abs(vp0))
        # relative velocity: a difference of velocities, so "relative" is to their size
        scale = max(abs(vd0), abs(vp0), abs(vd1), abs(vp1))
        newton = abs((vd1 - vp1) + e * u) / scale
        assert momentum <= ROUNDING, f"impact {k} at t={imp['t']}: momentum {momentum:.3g}"
        assert newton <= ROUNDING, f"impact {k} at t={imp['t']}: restitution {newton:.3g}"
        # the impulse on the piezo tip is its momentum change
        assert abs(imp["impulse"] - m_p * (vp1 - vp0)) <= ROUNDING * m_p * scale
        worst_momentum, worst_restitution = max(worst_momentum, momentum), \
            max(worst_restitution, newton)
    return worst_momentum, worst_restitution


# --- 1. impact laws ------------------------------------------------------------------------

@pytest.mark.parametrize("case", ["bounce_run", "many_run", "chatter_run"])
def test_momentum_and_restitution_at_every_impact(request, case):
    config, result = request.getfixturevalue(case)
    m_d, m_p = tip_masses(config)
    plastic = stick_times(result)
    assert len(result.impacts)
    check_impact_laws(result.impacts, m_d, m_p, config["contact"]["restitution"], plastic)
    if case == "chatter_run":
        # a stick starts at a plastic impact, or at a grazing contact where the tips press
        # on (no approach speed: no impulse and no impact row); a grazing touch where they
        # part is no contact at all
        at_impacts = plastic & {imp["t"] for imp in result.impacts}
        events = result.summary["statistics"]["events"]
        assert at_impacts
        assert len(plastic - at_impacts) <= events["grazing"]
        assert len(plastic) == events["stick"]
    else:
        assert not plastic
    # the rows around each impact carry the same velocities as the impacts list
    before = [r for r in rows(result) if r["event"] == "before_impact"]
    after = [r for r in rows(result) if r["event"] == "after_impact"]
    assert len(before) == len(after) == len(result.impacts)
    for imp, b, a in zip(result.impacts, before, after):
        assert b["time"] == a["time"] == imp["t"]
        assert (b["driving.zdot"], b["piezo.zdot"]) == (imp["vd_before"], imp["vp_before"])
        assert (a["driving.zdot"], a["piezo.zdot"]) == (imp["vd_after"], imp["vp_after"])
        assert abs(gap(config, b)) < 1e-9


# --- 2. the gap stays closed-or-open, never penetrated ---------------------------------------

@pytest.mark.parametrize("case", ["bounce_run", "many_run", "chatter_run"])
def test_gap_never_negative_in_bounce_mode(request, case):
    config, result = request.getfixturevalue(case)
    worst = min(gap(config, row) for row in rows(result))
    assert worst >= GAP_FLOOR, f"gap reaches {worst:.3g} m"


def test_gap_never_negative_while_engaged(controlled_run):
    config, result = controlled_run
    assert result.summary["statistics"]["events"]["wrong_side_engage"] == 0
    engaged = [row for row in rows(result) if row["controller.engaged"]]
    assert engaged and len(result.impacts)
    worst = min(gap(config, row) for row in engaged)
    assert worst >= GAP_FLOOR, f"gap reaches {worst:.3g} m while engaged"
    # and every impact happens while engaged
    for imp in result.impacts:
        row = next(r for r in rows(result) if r["event"] == "before_impact"
                   and r["time"] == imp["t"])
        assert row["controller.engaged"]


# --- 3. energy balance of the coupled system -------------------------------------------------

def initial_stored(fmu_dir, config):
    """energy_stored of both FMUs at the start (a run of length 0)."""
    params = fmu_parameters(config)
    total = 0.0
    for key, fmu in (("driving", "DrivingBeam"), ("piezo", "PiezoBimorph")):
        instance = FmuInstance(fmu_dir / f"{fmu}.fmu", f"{key}_t0", params[key])
        try:
            total += instance.get("energy_stored")
        finally:
            instance.close()
    return total


def ledger_totals(fmu_dir, config, result):
    led = result.summary["energy_ledger"]
    both = lambda name: led[f"driving.{name}"] + led[f"piezo.{name}"]  # noqa: E731
    return {"work_base": both("work_base"), "work_contact": both("work_contact"),
            "dissipated": both("energy_dissipated"),
            "stored": both("energy_stored") - initial_stored(fmu_dir, config),
            "harvested": result.timeseries["piezo.energy"][-1] - result.timeseries["piezo.energy"][0]}


def impact_losses(config, result):
    """sum over impacts of mu u^2 (1 - e_k^2) / 2, from the impacts list alone."""
    m_d, m_p = tip_masses(config)
    mu = m_d * m_p / (m_d + m_p)
    plastic = stick_times(result)
    e = config["contact"]["restitution"]
    return sum(0.5 * mu * (imp["vd_before"] - imp["vp_before"])**2
               * (1.0 - (0.0 if imp["t"] in plastic else e)**2) for imp in result.impacts)


@pytest.mark.parametrize("case", ["many_run", "chatter_run"])
def test_energy_ledger_consistent(fmu_dir, request, case):
    """work_base = dE_stored + dissipated + harvested + (losses at the contact)."""
    config, result = request.getfixturevalue(case)
    t = ledger_totals(fmu_dir, config, result)
    assert t["work_base"] > 0.0 and t["harvested"] > 0.0
    residual = t["work_base"] - (t["stored"] + t["dissipated"] + t["harvested"]) \
        + t["work_contact"]
    assert abs(residual) <= 1e-9 * t["work_base"], residual / t["work_base"]


def test_energy_balance_with_impact_losses(fmu_dir, many_run):
    config, result = many_run
    assert len(result.impacts) >= 20 and not stick_times(result)
    t = ledger_totals(fmu_dir, config, result)
    losses = impact_losses(config, result)
    assert losses > 0.0
    # the contact's net work is exactly the Newton losses computed from the impacts list
    assert abs(-t["work_contact"] - losses) <= 1e-6 * losses
    # and so the coupled system balances: base work = stored + damping + harvest + impacts
    residual = t["work_base"] - (t["stored"] + t["dissipated"] + t["harvested"] + losses)
    assert abs(residual) <= 1e-6 * t["work_base"], residual / t["work_base"]


# --- 4. impact times against an independent solution ----------------------------------------

def reference_impacts(config, n):
    """First n impacts (t, vd, vp) of the two lumped oscillators, by solve_ivp with a
    terminal gap event and a Newton restitution restart (tests/solve_ivp_reference.py)."""
    out = impact_times(lumped_parameters(config), 1e3, max_impacts=n)
    assert len(out) == n, "fewer impacts than asked for"
    return out


def test_the_solve_ivp_reference_refuses_equations_it_does_not_solve():
    """The reference is the point-mass model: a base-excited lumped beam with the
    Erturk-Inman correction (other base forcing) is refused, not silently compared."""
    path = Path(__file__).resolve().parent.parent / "benchmarks" / "impact_rich.toml"
    assert lumped_parameters(load_config(path))["md"] == 2e-3
    corrected = load_config(path, {"driving_beam.base_correction": True})
    with pytest.raises(ValueError, match="base-excited driving beam .* base_correction"):
        lumped_parameters(corrected)


def test_impact_times_agree_with_solve_ivp(values_runs):
    config, result = values_runs[5e-4]
    assert not stick_times(result)
    n = 8
    assert len(result.impacts) >= n
    ref = reference_impacts(config, n)
    dt = [abs(imp["t"] - t) for imp, (t, _, _) in zip(result.impacts, ref)]
    assert max(dt) <= 1e-11, dt     # measured: about 2.4e-13 s
    for imp, (_, vd, vp) in zip(result.impacts, ref):
        assert imp["vd_before"] == pytest.approx(vd, rel=1e-8, abs=1e-12)
        assert imp["vp_before"] == pytest.approx(vp, rel=1e-8, abs=1e-12)


def test_impact_times_independent_of_output_interval(values_runs):
    times = {dt: np.array([imp["t"] for imp in r.impacts])
             for dt, (_, r) in values_runs.items()}
    assert len({len(t) for t in times.values()}) == 1 and len(times[5e-4]) >= 8
    for dt in (1e-3, 2.5e-4):
        diff = np.max(np.abs(times[dt] - times[5e-4]))
        assert diff <= 1e-11, (dt, diff)   # measured: about 5e-13 s


@pytest.mark.parametrize("overrides, count", [
    ({"simulation.stop_time_s": 2.0}, 17),
    # the driving tip's second free peak (t = 0.1875 s) is 8.5974 mm above its rest: a
    # touch about 1 um deep inside the step [0.18, 0.19] s, whose ends have g > 0
    ({"simulation.stop_time_s": 0.2, "contact.gap_m": 8.5964e-3}, 1)])
def test_long_steps_find_the_impacts_of_the_exact_reference(fmu_dir, overrides, count):
    """Model I at 10 ms steps (clear steps under the bound on |g''|, and steps where it
    cannot rule a contact out, searched) has the impacts of the exact event-driven
    reference (``EventSimulation``: matrix exponentials of the coupled flow), a grazing
    touch inside one step included: none missed, each within 1e-12 s (measured 5e-16 s
    and 3e-14 s)."""
    config = load_config(BOUNCE, {"simulation.output_interval_s": 0.01,
                                  "simulation.max_step_s": 0.01, **overrides})
    result = simulate(config, fmu_dir=fmu_dir, progress=False)
    system = CoupledSystem(config)
    exact = EventSimulation(system).run(system.from_tips(0, 0, 0, 0, 0, 0), 0.0,
                                        config["simulation"]["stop_time_s"])
    assert len(result.impacts) == len(exact.impacts) == count
    times = np.array([imp["t"] for imp in result.impacts])
    assert np.max(np.abs(times - [imp["t"] for imp in exact.impacts])) < 1e-12
    assert result.summary["statistics"]["clear_steps"] > 0


# --- 5. chatter ends in sticking; release at zero contact force ------------------------------

def sticking_force(config, row, models=None):
    """lambda = (m_p F_d - m_d F_p) / (m_d + m_p) from the row's state (compressive > 0)."""
    models = models or build_models(config)
    drv, pz = models["driving"].model, models["piezo"].model
    q, w = config["excitation"]["amplitude_m"], 2.0 * math.pi * config["excitation"][
        "frequency_hz"]
    t = row["time"]
    zb, zbd = q * math.sin(w * t), q * w * math.cos(w * t)
    f_d = -drv.damping_q * (row["driving.zdot"] - zbd) - drv.stiffness_q * (row["driving.z"]
                                                                             - zb)
    f_p = (-pz.damping_q * row["piezo.zdot"] - pz.stiffness_q * row["piezo.z"]
           - pz.electrical.theta * row["piezo.voltage"])
    m_d, m_p = drv.effective_tip_mass, pz.effective_tip_mass
    return (m_p * f_d - m_d * f_p) / (m_d + m_p)


def stick_intervals(result):
    """[(stick row index, [inner row indices], release row index or None)]."""
    out, current = [], None
    for i, row in enumerate(rows(result)):
        if row["event"] == "stick":
            current = (i, [])
        elif current is not None and row["event"] == "release":
            out.append((current[0], current[1], i))
            current = None
        elif current is not None:
            current[1].append(i)
    if current is not None:
        out.append((current[0], current[1], None))
    return out


def test_sticks_and_releases_are_those_of_the_exact_reference(fmu_dir):
    """Model II's beams in bounce mode, 1.5 s: five chatter sequences end in sticking and
    each is released (contact force zero) with no touch right after, as in the exact
    event-driven reference (``EventSimulation``): 45 impacts, 5 sticks, 5 releases, no
    grazing contact. Whether the tips touch again right after a release is sensitive: when
    releases were located to about a microsecond, a second guess of the event search that
    moved the impact times by 1e-15 s added a stick here."""
    config = load_config(ROOT / "examples" / "model2_low_frequency.toml",
                         {"simulation.stop_time_s": 1.5, "contact.mode": "bounce"})
    assert_events_are_the_exact_references(config, fmu_dir, 1.5, {
        "impact": 45, "stick": 5, "release": 5, "grazing": 0})


def assert_events_are_the_exact_references(config, fmu_dir, stop: float, expected: dict):
    """The run's impacts, sticks, releases and grazing contacts are ``expected``, and those
    of the exact event-driven reference (``EventSimulation``) over [0, stop] s."""
    result = simulate(config, fmu_dir=fmu_dir, progress=False)
    system = CoupledSystem(config)
    exact = EventSimulation(system).run(system.from_tips(0, 0, 0, 0, 0, 0), 0.0, stop)
    events = result.summary["statistics"]["events"]
    assert {k: events[k] for k in expected} == {k: exact.events[k] for k in expected} == \
        expected


def test_releases_are_where_the_exact_contact_force_reaches_zero(chatter_run):
    """Each release lies where the contact force of the exact stuck motion (the reference's
    ``CoupledSystem.stuck_flow``) from the row before it falls to zero, to 2e-8 s: measured
    within 5.5e-9 s (the held-force steps between that row and the release's last saved
    state move the stuck motion by that much), against 1.2e-7 to 4.1e-7 s when the release
    was found to about a microsecond by the fit of held forces alone."""
    assert_releases_at_the_stuck_flows_zero(*chatter_run, 11, 2e-8)


def test_releases_are_at_the_exact_zero_at_1ms_output_too(fmu_dir):
    """At 1 ms output the fit of held forces puts two releases more than 1e-4 s but less
    than a fifth of a step ahead: the stuck step must stop before them (a step to the
    span searched held the tips 43-45 us past the force's zero). Within 1e-6 s: the longer
    held-force steps between the row and the release move the stuck motion by up to
    about 1e-7 s here."""
    config, result = run(fmu_dir, BOUNCE, {**CHATTER, "simulation.output_interval_s": 1e-3})
    assert_releases_at_the_stuck_flows_zero(config, result, 11, 1e-6)


def assert_releases_at_the_stuck_flows_zero(config, result, count: int, tolerance: float):
    """The run has ``count`` releases, each where the exact stuck motion from the row
    before it (``CoupledSystem.stuck_flow``) has its contact force fall to zero, to
    ``tolerance`` (s)."""
    system, table = CoupledSystem(config), rows(result)
    flow, lam = system.stuck_flow()
    scan = EventSimulation(system).scan
    releases = [i for i, row in enumerate(table) if row["event"] == "release"]
    assert len(releases) == count
    for i in releases:
        before, release = table[i - 1], table[i]
        y = system.from_tips(before["time"], before["driving.z"], before["driving.zdot"],
                             before["piezo.z"], before["piezo.zdot"], before["piezo.voltage"])
        tau = first_crossing(flow, y, 1e-3, lam, 0.0, scan)
        assert release["time"] - before["time"] == pytest.approx(tau, abs=tolerance)


def test_first_release_of_model_ii_is_the_exact_references(fmu_dir):
    """Model II's beams in bounce mode at 0.1 ms steps stick at 0.0686 s and release at
    0.1372 s where the exact event-driven reference does (``EventSimulation``: the stuck
    flow from its plastic impact), to 5e-8 s: measured 1.2e-8 s, what the steps' held
    forces leave of the stuck motion (1.7e-7 s at 0.25 ms steps, 1.2e-6 s at 0.5 ms); it
    was 1.6e-7 s when the release was found to about a microsecond."""
    config = load_config(ROOT / "examples" / "model2_low_frequency.toml",
                         {"simulation.stop_time_s": 0.2, "contact.mode": "bounce",
                          "simulation.output_interval_s": 1e-4})
    result = simulate(config, fmu_dir=fmu_dir, progress=False)
    system = CoupledSystem(config)
    exact = EventSimulation(system)
    run = exact.run(system.from_tips(0, 0, 0, 0, 0, 0), 0.0, 0.2)
    stick = next(impact for impact in run.impacts if impact["stick"])
    flow, lam = system.stuck_flow()
    tau = first_crossing(flow, stick["y_after"], 0.2 - stick["t"], lam, 0.0, exact.scan)
    releases = [row["time"] for row in rows(result) if row["event"] == "release"]
    assert run.events["release"] == len(releases) == 1
    assert releases[0] == pytest.approx(stick["t"] + tau, abs=5e-8)


def test_chatter_at_short_steps_has_the_exact_references_events(fmu_dir):
    """The chatter run at 0.25 ms steps: 131 impacts, 11 sticks and 11 releases, no grazing
    contact, as in the exact reference. A release at the contact force's exact zero parts
    the tips with g = g' = g'' = 0; counted as a contact, their touch at rounding level
    right after one (about 1.6e-7 s later, g about -1e-17 m) was a grazing contact and
    a stick and release more."""
    config = load_config(BOUNCE, {**CHATTER, "simulation.output_interval_s": 2.5e-4})
    assert_events_are_the_exact_references(config, fmu_dir, 1.0, {
        "impact": 131, "stick": 11, "release": 11, "grazing": 0})


def test_chatter_ends_in_sticking_in_bounded_time(chatter_run):
    config, result = chatter_run
    stats = result.summary["statistics"]
    # bounded work, not wall time (shared machines): the master takes its output steps plus
    # a bounded number of trial steps per event (measured: 2152 steps, 2609 rollbacks for
    # 131 impacts and 11 sticks); a Zeno accumulation of impacts would blow both up
    events = stats["events"]["impact"] + stats["events"]["stick"] + stats["events"]["release"]
    outputs = config["simulation"]["stop_time_s"] / config["simulation"]["output_interval_s"]
    assert stats["communication_steps"] <= outputs + 10 * events
    assert stats["rollbacks"] <= 100 * events
    assert stats["events"]["stick"] >= 1
    assert 0 < stats["events"]["impact"] == len(result.impacts) < 2000
    assert stats["events"]["release"] in (stats["events"]["stick"],
                                          stats["events"]["stick"] - 1)
    assert rows(result)[-1]["time"] == pytest.approx(config["simulation"]["stop_time_s"],
                                                    abs=1e-12)
    names = {p["phase"] for p in result.phases}
    assert {"stick", "chattering"} <= names
    # while stuck the tips stay together
    for _, inner, _ in stick_intervals(result):
        for i in inner:
            assert abs(gap(config, rows(result)[i])) <= 1e-12


def test_sticking_force_positive_and_matches_contact_force(chatter_run):
    """lambda > 0 from the stick to the release; the recorded contact.force, a step-held
    force, equals the weighted mean of lambda over its step, (2/3) lambda(t0) + (1/3)
    lambda(t1) to first order (the master's own reading: lambda0 + lambda' h / 3)."""
    config, result = chatter_run
    table, worst, models = rows(result), 0.0, build_models(config)
    for start, inner, _ in stick_intervals(result):
        lams = {i: sticking_force(config, table[i], models) for i in [start, *inner]}
        peak = max(lams.values())
        for i, lam in lams.items():
            assert lam > 0.0, f"lambda = {lam} at t = {table[i]['time']} while stuck"
        for prev, i in zip(inner, inner[1:]):
            mean = (2.0 * lams[prev] + lams[i]) / 3.0
            assert table[i]["contact.force"] > 0.0
            error = abs(table[i]["contact.force"] - mean)
            worst = max(worst, error / peak)
            assert error <= 0.03 * peak, (table[i]["time"], table[i]["contact.force"], mean)
            if mean > 0.25 * peak:     # a few percent of the local value away from zero
                assert error <= 0.03 * mean, (table[i]["time"], table[i]["contact.force"], mean)
    assert 0.0 < worst     # measured: 3.5e-3 of the peak, 1.0e-2 of the local value


def test_release_where_contact_force_crosses_zero(chatter_run):
    """At each release lambda (from the released state) is ~0 compared with its peak."""
    config, result = chatter_run
    table, ratios, models = rows(result), [], build_models(config)
    for start, inner, release in stick_intervals(result):
        if release is None:
            continue
        peak = max(sticking_force(config, table[i], models) for i in [start, *inner])
        ratios.append((table[release]["time"],
                       sticking_force(config, table[release], models) / peak))
    assert ratios
    worst = max(ratios, key=lambda tr: abs(tr[1]))
    assert abs(worst[1]) < 1e-3, f"lambda/peak at release up to {worst[1]:.3g} (t = " \
        f"{worst[0]:.9g} s); all: {[(round(t, 6), float(f'{r:.2g}')) for t, r in ratios]}"


def test_release_starts_free_flight_from_grazing(chatter_run):
    """docs/design.md: after the release free flight starts from g = 0, g' = 0."""
    config, result = chatter_run
    releases = [row for row in rows(result) if row["event"] == "release"]
    assert releases
    speeds = [(row["time"], row["piezo.zdot"] - row["driving.zdot"]) for row in releases]
    for row in releases:
        assert abs(gap(config, row)) <= 1e-12
    worst = max(speeds, key=lambda ts: abs(ts[1]))
    stick_velocity = config["contact"]["stick_velocity_m_per_s"]
    assert abs(worst[1]) <= 10 * stick_velocity, \
        f"g' = {worst[1]:.3g} m/s at the release at t = {worst[0]:.9g} s"


def test_stick_row_shows_the_common_velocity(chatter_run):
    """The 'stick' row follows the plastic impact at the same time: both tips move with the
    common velocity of the after_impact row, not with their velocities before it."""
    _, result = chatter_run
    table = rows(result)
    for i, row in enumerate(table):
        if row["event"] != "stick":
            continue
        after = table[i - 1]
        assert after["event"] == "after_impact" and after["time"] == row["time"]
        assert after["driving.zdot"] == pytest.approx(after["piezo.zdot"], abs=1e-15)
        assert (row["driving.zdot"], row["piezo.zdot"]) == pytest.approx(
            (after["driving.zdot"], after["piezo.zdot"]), abs=1e-12), f"t = {row['time']}"


# --- 6. controlled and pluck modes --------------------------------------------------------

def per_cycle(result, frequency, stop_time):
    """Number of impacts in each whole excitation cycle [k T, (k + 1) T)."""
    cycles = int(math.floor(stop_time * frequency + 1e-9))
    counts = np.zeros(cycles, dtype=int)
    for imp in result.impacts:
        k = int(math.floor(imp["t"] * frequency))
        if k < cycles:
            counts[k] += 1
    return counts


def test_controlled_one_impact_per_cycle(controlled_run):
    config, result = controlled_run
    f = config["excitation"]["frequency_hz"]
    counts = per_cycle(result, f, config["simulation"]["stop_time_s"])
    assert len(counts) >= 10
    assert list(counts[4:]) == [1] * len(counts[4:]), counts
    assert result.summary["statistics"]["events"]["stick"] == 0
    # the steady impacts come at one phase of the cycle
    phases = [(imp["t"] * f) % 1.0 for imp in result.impacts if imp["t"] * f >= 4]
    assert max(phases) - min(phases) < 0.02, phases


def test_pluck_two_plucks_per_cycle(pluck_run):
    config, result = pluck_run
    f, stop = config["excitation"]["frequency_hz"], config["simulation"]["stop_time_s"]
    events = result.summary["statistics"]["events"]
    assert events["impact"] == 0 and events["stick"] == 0
    assert events["pluck"] == len(result.impacts) == result.summary["impacts"]
    counts = per_cycle(result, f, stop)
    assert len(counts) >= 8
    assert list(counts[2:]) == [2] * len(counts[2:]), counts
    whole = len(counts)
    assert 2 * whole - 2 <= events["pluck"] <= 2 * (whole + 1)
    # the two plucks of a cycle go in opposite directions (upward and downward strokes)
    for imp in result.impacts:
        if imp["t"] * f >= 2:
            assert imp["impulse"] != 0.0
    signs = [math.copysign(1, imp["impulse"]) for imp in result.impacts if imp["t"] * f >= 2]
    assert all(a != b for a, b in zip(signs, signs[1:])), signs


def test_pluck_rearms_at_the_stroke_reversal_inside_a_long_step(fmu_dir):
    """With 40 ms communication steps (0.28 T) the driving tip reverses and crosses the
    bimorph again within one step: the reversal is located inside the step, so no pluck
    is lost (re-arming at step ends lost 3 of 14), and the plucks are those of the exact
    event-driven run."""
    config, result = run(fmu_dir, PLUCK, {"simulation.stop_time_s": 1.0,
                                          "simulation.output_interval_s": 0.04,
                                          "simulation.max_step_s": 0.04})
    system = CoupledSystem(config)
    exact = EventSimulation(system).run(system.from_tips(0, 0, 0, 0, 0, 0), 0.0, 1.0)
    assert len(result.impacts) == len(exact.impacts) == 14
    times = np.array([imp["t"] for imp in result.impacts])
    assert np.max(np.abs(times - [imp["t"] for imp in exact.impacts])) < 1e-10
    assert result.summary["statistics"]["events"]["reversal"] >= 13


# --- 7. failures mid-run --------------------------------------------------------------------

FAILING_SLAVE = textwrap.dedent('''
    from pythonfmu import Fmi2Causality, Fmi2Slave, Real


    class FailAfter(Fmi2Slave):
        description = "doStep fails once the time reaches 0.05 s"

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.fail_time = 0.05
            self.clock = 0.0
            self.register_variable(Real("clock", causality=Fmi2Causality.output))

        def do_step(self, current_time, step_size):
            if current_time >= self.fail_time - 1e-12:
                return False
            self.clock = current_time + step_size
            return True
''')


@pytest.fixture(scope="module")
def failing_fmu(tmp_path_factory):
    from pythonfmu.builder import FmuBuilder
    src = tmp_path_factory.mktemp("failing_src")
    script = src / "FailAfter.py"
    script.write_text(FAILING_SLAVE)
    dest = tmp_path_factory.mktemp("failing_fmu")
    return Path(FmuBuilder.build_FMU(script, dest=dest, canGetAndSetFMUstate=True,
                                     canSerializeFMUstate=True))


def test_fmu_error_mid_run_keeps_what_was_simulated(fmu_dir, failing_fmu, tmp_path):
    config = load_config(BOUNCE)
    params = fmu_parameters(config)
    instances = []
    try:
        driving = FmuInstance(fmu_dir / "DrivingBeam.fmu", "driving", params["driving"])
        instances.append(driving)
        piezo = FmuInstance(fmu_dir / "PiezoBimorph.fmu", "piezo", params["piezo"])
        instances.append(piezo)
        failing = FmuInstance(failing_fmu, "failing")
        instances.append(failing)
        probes = {"driving.z": (driving, "z"), "driving.zdot": (driving, "zdot"),
                  "piezo.z": (piezo, "z"), "piezo.zdot": (piezo, "zdot"),
                  "failing.clock": (failing, "clock")}
        out = tmp_path / "run"
        recorder = Recorder(out, probes)
        c = config["contact"]
        settings = Settings(mode="bounce", restitution=c["restitution"], rest_gap=c["gap_m"],
                            max_step=5e-4, output_interval=5e-4)
        master = Master(driving, piezo, settings, recorder, others=[failing])
        try:
            with pytest.raises(FmuError) as caught:
                master.run(0.2)
        finally:
            recorder.close()
        assert "failing" in str(caught.value) and "doStep" in str(caught.value)
    finally:
        for instance in instances:
            instance.close()

    with open(out / "timeseries.csv") as handle:
        rows = list(csv.DictReader(handle))
    times = [float(r["time"]) for r in rows]
    assert len(rows) == len(recorder.rows) > 90
    assert times[0] == 0.0 and times == sorted(times)
    assert 0.045 <= times[-1] <= 0.0505
    assert float(rows[-1]["failing.clock"]) == pytest.approx(times[-1], abs=1e-12)
    with open(out / "impacts.csv") as handle:
        impacts = list(csv.DictReader(handle))
    assert len(impacts) == len(recorder.impacts) >= 1     # the first impact, t = 0.031 s
    assert all(float(i["t"]) < 0.05 for i in impacts)


def cli(args, fmu_dir, cwd):
    env = dict(os.environ, PIEZOFMU_FMU_DIR=str(fmu_dir))
    return subprocess.run([sys.executable, "-m", "piezofmu.cli", *args], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=120)


def test_cli_bad_config_key_exits_2_with_one_line(fmu_dir, tmp_path):
    text = BOUNCE.read_text().replace("[contact]\n", "[contact]\nbogus_key = 1.0\n")
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    done = cli(["simulate", str(bad), "--out", str(tmp_path / "out")], fmu_dir, tmp_path)
    assert done.returncode == 2, done
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "contact.bogus_key" in lines[0], done.stderr
    # a value out of range given with --set: the same
    done = cli(["simulate", str(BOUNCE), "--out", str(tmp_path / "out2"),
                "--set", "contact.restitution=1.5"], fmu_dir, tmp_path)
    assert done.returncode == 2, done
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "contact.restitution" in lines[0], done.stderr


# --- 8. the master over FMUs of the user's choice ------------------------------------------

def test_master_couples_two_driving_beam_fmus(fmu_dir):
    """A stiff DrivingBeam with a fixed base stands in for the bimorph."""
    beam = dict(model="lumped", parameters_from="values", base_amplitude=0.002,
                base_frequency=7.96, z_start=0.0, zdot_start=0.0)
    low = dict(beam, mass=0.0005, stiffness=1.25, damping_ratio=0.02, base_excited=True)
    up = dict(beam, mass=0.002, stiffness=800.0, damping_ratio=0.01, base_excited=False)
    e, delta = 0.7, 0.001
    lower = FmuInstance(fmu_dir / "DrivingBeam.fmu", "lower", low)
    upper = None
    try:
        upper = FmuInstance(fmu_dir / "DrivingBeam.fmu", "upper", up)
        probes = {"lower.z": (lower, "z"), "lower.zdot": (lower, "zdot"),
                  "upper.z": (upper, "z"), "upper.zdot": (upper, "zdot")}
        recorder = Recorder(None, probes, lower="lower", upper="upper")
        master = Master(lower, upper, Settings(mode="bounce", restitution=e, rest_gap=delta,
                                               max_step=5e-4, output_interval=5e-4), recorder)
        master.run(0.6)
        contact = lower.get("work_contact") + upper.get("work_contact")
    finally:
        lower.close()
        if upper is not None:
            upper.close()
    assert master.stats.events["stick"] == 0
    assert len(recorder.impacts) >= 3
    check_impact_laws(recorder.impacts, 0.0005, 0.002, e)
    assert min(r["upper.z"] - r["lower.z"] + delta for r in recorder.rows) >= GAP_FLOOR
    mu = 0.0005 * 0.002 / 0.0025
    losses = sum(0.5 * mu * (i["vd_before"] - i["vp_before"])**2 * (1 - e**2)
                 for i in recorder.impacts)
    assert -contact == pytest.approx(losses, rel=1e-6)


def test_touch_and_return_inside_one_step_is_found(fmu_dir):
    """An undamped driving beam that just reaches the bimorph's tip: the tips touch and
    part within 1.8 ms, inside one 10 ms communication step whose ends both have g > 0.
    The impact time is the analytic zero of g = z_p - (v0/w) sin(w t) + delta."""
    m, k, delta = 0.5e-3, 1.25, 1.0e-3
    w = math.sqrt(k / m)
    v0 = 1.001 * delta * w                    # amplitude 1.001 delta
    t_star = math.asin(delta * w / v0) / w    # 0.0305 s, in the step [0.03, 0.04]
    config = load_config(BOUNCE, {
        "excitation.amplitude_m": 0.0, "driving_beam.damping_ratio": 0.0,
        "driving_beam.mass_kg": m, "driving_beam.stiffness_n_per_m": k,
        "contact.gap_m": delta, "initial.driving_zdot_m_per_s": v0,
        "simulation.stop_time_s": 0.05, "simulation.output_interval_s": 0.01,
        "simulation.max_step_s": 0.01})
    gap_at = [v0 / w * math.sin(w * t) for t in (0.03, 0.04)]
    assert all(z < delta for z in gap_at)      # g > 0 at both ends of the step
    result = simulate(config, fmu_dir=fmu_dir, progress=False)
    assert len(result.impacts), "the touch inside the step was missed"
    assert result.impacts[0]["t"] == pytest.approx(t_star, abs=1e-11)
    assert result.impacts[0]["vd_before"] == pytest.approx(v0 * math.cos(w * t_star), rel=1e-6)
