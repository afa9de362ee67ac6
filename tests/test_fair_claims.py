"""The fair baselines of the claims (issue 12) against closed forms written out here:
the optimal load of the directly excited bimorph, the two-way-coupled model III energy
balance, Erturk and Inman's lumped correction against the Euler-Bernoulli mode, and the
tip-mass resonances of Erturk and Inman's bimorph (45.6 Hz short / 48.4 Hz open circuit)."""
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq, minimize_scalar

from piezofmu.analysis import power
from piezofmu.analysis.system import CoupledSystem
from piezofmu.run.config import load_config
from piezofmu.run.simulation import simulate

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
MODEL1 = EXAMPLES / "model1_bounce.toml"


def _steady_voltage(model, omega, amplitude, resistance):
    """Complex voltage amplitude: the 2x2 harmonic system solved numerically.
    [k - m W^2 + j W c, theta_m; -j W theta, j W C + 1/R] [q; v] = [I W^2 Q; 0]."""
    el = model.electrical
    theta_m = el.theta if el.backward_coupling else 0.0
    a = np.array([[model.stiffness_q - model.mass_q * omega**2 + 1j * omega * model.damping_q,
                   theta_m],
                  [-1j * omega * el.theta, 1j * omega * el.capacitance + 1 / resistance]])
    return np.linalg.solve(a, [model.base_inertia * omega**2 * amplitude, 0.0])[1]


@pytest.mark.parametrize("kind", ["lumped", "euler_bernoulli"])
@pytest.mark.parametrize("frequency, amplitude", [(1.6, 0.02), (7.96, 2e-3), (15.12, 0.05),
                                                  (120.0, 1e-5)])
def test_optimal_load_of_the_directly_excited_bimorph(kind, frequency, amplitude):
    config = load_config(MODEL1, {"excitation.frequency_hz": frequency,
                                  "excitation.amplitude_m": amplitude, "piezo.model": kind})
    system = CoupledSystem(config)
    model = power.direct_bimorph(system).model
    w = system.omega

    def closed_power(log_r):
        r = math.exp(log_r)
        return abs(_steady_voltage(model, w, amplitude, r))**2 / (2 * r)

    best = minimize_scalar(lambda x: -closed_power(x), bounds=(math.log(1e2), math.log(1e9)),
                           method="bounded", options={"xatol": 1e-10})
    r_opt = power.optimal_load(system)
    assert r_opt == pytest.approx(math.exp(best.x), rel=1e-4)
    # the exact periodic steady state (one-period map of the LTI flow) on R_opt and on the
    # configured load: the harmonic closed form to 1e-9, and R_opt is the better load
    p_opt = power.direct_power(system, r_opt)
    p_cfg = power.direct_power(system)
    assert p_opt == pytest.approx(closed_power(math.log(r_opt)), rel=1e-9)
    assert p_cfg == pytest.approx(closed_power(math.log(config["piezo"]["resistance_ohm"])),
                                  rel=1e-9)
    assert p_opt >= p_cfg
    for off in (0.98, 1.02):
        assert power.direct_power(system, off * r_opt) < p_opt


def test_optimal_load_is_one_over_omega_cp_off_resonance():
    """Far below resonance the coupling term is small: R_opt -> 1 / (W C_p)."""
    system = CoupledSystem(load_config(MODEL1, {"excitation.frequency_hz": 1.6,
                                                "piezo.backward_coupling": False}))
    cp = system.piezo.model.electrical.capacitance
    assert power.optimal_load(system) == pytest.approx(1 / (system.omega * cp), rel=1e-3)


# --- model III two-way coupled: the plucks pay for what is harvested ---------------------
def _pluck_ledger(backward_coupling):
    result = simulate(load_config(EXAMPLES / "model3_pluck.toml",
                                  {"simulation.stop_time_s": 1.0,
                                   "piezo.backward_coupling": backward_coupling}))
    assert bool(result.summary["warnings"]) == (not backward_coupling)
    ledger = result.summary["energy_ledger"]
    spent = (ledger["piezo.energy_stored"] + ledger["piezo.energy_dissipated"]
             + result.summary["energy_j"])          # from rest: nothing stored at t = 0
    return ledger["piezo.work_contact"], spent, result.summary["energy_j"]


def test_model3_two_way_coupled_energy_balance():
    delivered, spent, harvested = _pluck_ledger(True)
    assert delivered > 0 and spent == pytest.approx(delivered, rel=1e-9)
    assert 0 < harvested < delivered


def test_model3_one_way_coupling_creates_energy():
    """Without the theta v term the load draws nothing from the mechanics: the bimorph
    harvests more than the plucks deliver (the upper bound the claims do not use)."""
    delivered, spent, harvested = _pluck_ledger(False)
    assert harvested > delivered and spent > 1.5 * delivered


# --- Erturk and Inman's lumped correction --------------------------------------------------
def _mode_with_tip_mass(r):
    """Frequency root b, and I_1 Phi(L) of the mass-normalised first mode of a cantilever
    with tip mass ratio r = M_t/(m L) (unit beam mass and length), written out here."""
    def eq(b):
        return 1 + math.cos(b) * math.cosh(b) + b * r * (math.cos(b) * math.sinh(b)
                                                         - math.sin(b) * math.cosh(b))
    b = brentq(eq, 0.1, 1.9, xtol=1e-14)
    s = ((math.sin(b) - math.sinh(b) + b * r * (math.cos(b) - math.cosh(b)))
         / (math.cos(b) + math.cosh(b) - b * r * (math.sin(b) - math.sinh(b))))

    def phi(x):
        return math.cos(b * x) - math.cosh(b * x) + s * (math.sin(b * x) - math.sinh(b * x))
    norm = quad(lambda x: phi(x)**2, 0, 1, epsrel=1e-13)[0] + r * phi(1)**2
    forcing = (quad(phi, 0, 1, epsrel=1e-13)[0] + r * phi(1)) * phi(1) / norm
    return b, forcing


@pytest.mark.parametrize("ratio", [0.0, 0.1, 0.5, 1.0, 3.0, 20.0])
def test_lumped_correction_is_the_first_mode_forcing(ratio):
    from piezofmu.physics import euler_bernoulli as eb
    b, forcing = _mode_with_tip_mass(ratio)
    assert eb.eigenvalue(ratio) == pytest.approx(b, rel=1e-12)
    mode = eb.FirstMode(1.0, 1.0, ratio)
    assert mode.tip_amplitude * mode.participation == pytest.approx(forcing, rel=1e-10)
    # the 2008 fit: within 1e-4 of the exact first-mode value
    assert eb.lumped_base_correction(ratio) == pytest.approx(forcing, rel=1e-4)


@pytest.mark.parametrize("tip_mass", [0.0, 0.012])
def test_lumped_directly_excited_bimorph_agrees_with_euler_bernoulli(tip_mass):
    """Quasi-static (1.6 Hz), the corrected lumped bimorph gives the Euler-Bernoulli voltage
    to within 8 % (what remains is the static tip-load shape of the lumped coupling and
    stiffness: tip slope/deflection 1.5 / L against Phi'(L) / Phi(L) = 1.38 / L, and f_sc
    120.3 against 118.6 Hz); uncorrected it is off by the factor mu (1.57 without a tip
    mass, 1.09 with 12 g)."""
    over = {"excitation.frequency_hz": 1.6, "excitation.amplitude_m": 0.02,
            "piezo.tip_mass_kg": tip_mass}

    def volts(kind, correction=True):
        system = CoupledSystem(load_config(MODEL1, {**over, "piezo.model": kind,
                                                    "piezo.base_correction": correction}))
        return power.direct_steady_state(system)[2]

    eb_v, lumped_v, bare_v = volts("euler_bernoulli"), volts("lumped"), volts("lumped", False)
    from piezofmu.physics import euler_bernoulli as eb
    beam = load_config(MODEL1)["piezo"]
    assert lumped_v / bare_v == pytest.approx(
        eb.lumped_base_correction(tip_mass / _bimorph_mass(beam)), rel=1e-9)
    assert lumped_v == pytest.approx(eb_v, rel=0.08)
    assert abs(lumped_v / eb_v - 1) < abs(bare_v / eb_v - 1)


def _bimorph_mass(p):
    return ((2 * p["piezo_density_kg_per_m3"] * p["piezo_thickness_m"]
             + p["substrate_density_kg_per_m3"] * p["substrate_thickness_m"])
            * p["width_m"] * p["length_m"])


# --- Erturk and Inman's bimorph with its 12 g tip mass --------------------------------------
@pytest.mark.parametrize("resistance, measured_hz", [(1e-3, 45.6), (1e12, 48.4)])
def test_tip_mass_resonances_of_erturk_and_inmans_bimorph(instantiate, resistance,
                                                          measured_hz):
    """Free vibration of the PiezoBimorph FMU (geometry defaults: Erturk and Inman 2009,
    12 g tip mass, undamped) near short and open circuit: the frequency of its tip zero
    crossings against the measured resonances (0.5 %)."""
    inst = instantiate("PiezoBimorph", model="euler_bernoulli", parameters_from="geometry",
                       tip_mass=0.012, damping_ratio=0.0, resistance=resistance,
                       base_excited=False, z_start=1e-4)
    h, crossings, last = 1e-4, [], inst.get("z")
    while len(crossings) < 41:
        inst.step(h)
        z = inst.get("z")
        if last * z < 0:
            crossings.append(inst.time - h * z / (z - last))
        last = z
    found = 0.5 / np.polyfit(np.arange(len(crossings)), crossings, 1)[0]
    assert found == pytest.approx(measured_hz, rel=5e-3)


# --- branches.csv: stability and bifurcation apart, each located point once -----------------
def test_branch_rows_label_each_located_point_once():
    from piezofmu.analysis import diagram
    config = load_config(MODEL1, {"contact.restitution": 0.9})
    branches = diagram.bifurcation_diagram(config, 8.5, 8.75, log=lambda *a: None)
    assert len(branches) >= 2 and branches[1].n == 2       # a P-2 branch switched at a PD
    rows = diagram.rows(branches)
    pd_rows = [r for r in rows if r["bifurcation"] == "PD"]
    located = sorted(p.frequency for b in branches for p in b.points if p.label == "PD")
    distinct = [f for i, f in enumerate(located) if i == 0 or f - located[i - 1] > 1e-7 * f]
    assert len(pd_rows) == len(distinct) >= 1
    assert all(r["stability"] == "critical" for r in pd_rows)
    assert {r["stability"] for r in rows} <= {"stable", "unstable", "critical", "grazing"}
    # the end of the P-2 branch where it merges with P-1 again is a PD, not a fold
    p2_rows = [r for r in rows if r["period"] == 2]
    assert not any(r["bifurcation"] == "SN" for r in p2_rows)
    text = "\n".join(diagram.summary(branches))
    assert sum(f"PD at {f:.9g} Hz" in text for f in distinct) == len(distinct)
    for f in distinct:
        assert text.count(f"PD at {f:.9g} Hz") == 1


# --- brute force and the rotation number --------------------------------------------------
def test_rotation_number_of_a_rotation():
    """Points of the linear map x -> r R(2 pi rho) x about a centre (an invariant circle
    seen through a tilted, scaled projection) turn by rho per step exactly."""
    from piezofmu.analysis import brute_force
    rho, r = 0.1372, 0.999
    angle = 2 * math.pi * rho
    rot = r * np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    x, pts = np.array([1.0, 0.0]), []
    for _ in range(200):
        pts.append(x)
        x = rot @ x
    embed = np.array([[2.0, 0.3], [0.1, 1e-3], [0.5, -0.7]])     # 2-D circle in 3-D
    samples = np.array(pts) @ embed.T + np.array([5.0, -1.0, 2.0])
    assert brute_force.rotation_number(samples) == pytest.approx(rho, abs=1e-3)
    assert brute_force.classify(samples)[0] == "quasi-periodic"
    # a P-3 sequence is periodic, not quasi-periodic
    assert brute_force.classify(np.array([pts[k % 3] for k in range(30)]))[0] == "P-3"


def test_brute_force_settles_on_the_stable_p1_orbit():
    """At 8 Hz (model I, e = 0.9) the event-driven sweep from rest settles on the stable
    P-1 orbit Newton finds: one impact per period at its impact velocity and power."""
    from piezofmu.analysis import brute_force, orbits
    config = load_config(MODEL1, {"contact.restitution": 0.9})
    point = brute_force.brute_force(config, 8.0, 8.01, 2, transient=150, record=20, workers=1,
                                    directions=("up",))[0]
    orbit = orbits.find_orbit(CoupledSystem(config, 8.0), 1)
    assert orbit.stability == "stable"
    assert point.motion == "P-1" and point.impacts_per_period == 1.0
    hit = orbit.switching_points()[0]
    assert np.allclose(point.impact_velocities, hit["vd_before"], rtol=1e-6)
    assert point.average_power == pytest.approx(orbit.power, rel=1e-5)


def test_bifurcation_brute_force_command(tmp_path, capsys):
    import csv
    from piezofmu.cli import main
    out = tmp_path / "bf"
    code = main(["bifurcation", str(MODEL1), "--from", "8.0", "--to", "8.1", "--out", str(out),
                 "--set", "contact.restitution=0.9", "--brute-force", "--points", "2",
                 "--transient", "40", "--record", "10", "--workers", "2", "--no-plots"])
    assert code == 0
    rows = list(csv.DictReader(open(out / "brute_force.csv")))
    assert {r["sweep"] for r in rows} == {"up", "down"}
    assert {round(float(r["frequency_hz"]), 6) for r in rows} == {8.0, 8.1}
    assert "sweep up: 8-8.1 Hz" in capsys.readouterr().out
    code = main(["bifurcation", str(MODEL1), "--from", "8.0", "--to", "8.1", "--out", str(out),
                 "--brute-force", "--points", "0"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["piezofmu: error: --points must be > 0, got 0"]


# --- demo: what it does with a bounce config, peak over the steady window -------------------
def test_demo_says_what_it_does_with_a_bounce_config(tmp_path, fmu_dir, monkeypatch):
    from piezofmu.studies import demo
    monkeypatch.setenv("PIEZOFMU_FMU_DIR", str(fmu_dir))
    lines = []
    table = demo.run(tmp_path, MODEL1, {"simulation.stop_time_s": 0.2}, progress=False,
                     echo=lines.append)
    assert lines[0] == (f"{MODEL1}: contact.mode = bounce; the demo runs this harvester with "
                        "the impact controller (contact.mode = controlled, the [controller] "
                        "section defaults) and without it (bounce)")
    # the peak voltage is that of the same window as the average power (t >= 0.1 s)
    rows = __import__("csv").DictReader(open(tmp_path / "uncontrolled" / "timeseries.csv"))
    late = [abs(float(r["piezo.voltage"])) for r in rows if float(r["time"]) >= 0.1]
    assert table[1]["peak_voltage_v"] == pytest.approx(max(late), rel=1e-9)


# --- past a Neimark-Sacker point: the invariant circle --------------------------------------
@pytest.fixture(scope="module")
def ns_branch():
    """Model III with e = 0.3: its P-1 branch loses stability at a Neimark-Sacker point
    near 10.385 Hz (a complex pair through the unit circle)."""
    from piezofmu.analysis import diagram
    config = load_config(EXAMPLES / "model3_pluck.toml", {"contact.restitution": 0.3})
    branch = diagram.bifurcation_diagram(config, 10.36, 10.40, switch=False,
                                         log=lambda *a: None)[0]
    k = next(i for i, p in enumerate(branch.points) if p.label == "NS")
    return branch, k


def test_quasi_periodic_motion_past_the_neimark_sacker_point(ns_branch):
    """Just past a supercritical NS the perturbed (unstable) P-1 orbit settles on a small
    invariant circle around it, turning by arg(lambda) / 2 pi per period; before it (where
    |lambda| < 0.95) the perturbation dies out (P-1)."""
    from piezofmu.analysis import brute_force
    branch, k = ns_branch
    ns = branch.points[k]
    lead = ns.orbit.eigenvalues[np.argmax(np.abs(ns.orbit.eigenvalues))]
    assert abs(abs(lead) - 1) < 1e-6 and abs(lead.imag) > 0.1
    rho0 = abs(np.angle(lead)) / (2 * math.pi)
    before = [p for p in branch.points[:k]
              if p.label == "" and np.max(np.abs(p.orbit.eigenvalues)) < 0.95][-1]
    assert brute_force.invariant_circle(before.orbit).motion == "P-1"
    # 0.2 mHz past the NS: a small circle, turning by rho0 (the normal form: rho - rho0
    # and the circle's size grow with the distance from the NS)
    from piezofmu.analysis import orbits
    f_near = ns.frequency + 2e-4
    near = orbits.analyse(orbits.solve(CoupledSystem(ns.orbit.system.config, f_near),
                                       orbits.guess_at(ns.orbit, f_near)))
    assert near.stability == "unstable"
    close = brute_force.invariant_circle(near)
    assert close.motion == "quasi-periodic"
    assert close.rotation_number == pytest.approx(rho0, abs=5e-4)
    beyond = brute_force.circles_after_ns([branch], count=2)
    assert beyond and beyond[0].frequency > f_near
    first = beyond[0]
    assert first.motion == "quasi-periodic"
    assert first.rotation_number == pytest.approx(rho0, abs=5e-3)

    # the band of impact velocities contains the unstable orbit's, and widens away from NS
    orbit = next(p.orbit for p in branch.points if p.frequency == first.frequency)
    hit = max(sp["vd_before"] for sp in orbit.switching_points())   # the upward pluck
    upper = [v for v in first.impact_velocities if v > 0]
    assert min(upper) < hit < max(upper)
    near_upper = [v for v in close.impact_velocities if v > 0]
    assert max(near_upper) - min(near_upper) < max(upper) - min(upper)
    assert 0 < first.average_power < 2 * orbit.power


def test_tip_mass_out_of_range_is_a_config_error():
    from piezofmu.run.config import ConfigError
    with pytest.raises(ConfigError, match=r"driving_beam.tip_mass_kg must be in \[0.0, 100000.0\]"):
        load_config(MODEL1, {"driving_beam.tip_mass_kg": -1e-3})
    # with lumped values the tip mass is part of mass_kg (0.5 g here)
    with pytest.raises(ConfigError, match=r"tip_mass must be in \[0, mass = 0.0005\) kg"):
        load_config(MODEL1, {"driving_beam.tip_mass_kg": 5e-4})
