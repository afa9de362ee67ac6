"""The compliant contact (ContactForce FMU, physics.compliant_contact) and the SSP export.

* The force law, its gate and latched approach speed, through the FMU alone.
* The restitution of one compliant collision of two free masses equals the configured e:
  solve_ivp on the physics module's force law, and the FMU coupled to the two masses.
* The SSP archive (piezofmu.packaging.ssp) loads in libcosim with every parameter binding applied
  (Reals, Booleans, Strings), and as the contact stiffness grows its impact times and
  harvested power converge to the event-exact orchestrator's (piezofmu.run.simulation).

libcosim runs the Python FMUs in this process, some 200 us per communication step for the
four FMUs: the convergence runs take about 130 000 steps in all.
"""
import gc
import math
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from piezofmu.run.config import load_config
from piezofmu.cosim.instance import FmuError
from piezofmu.run.wiring import fmu_parameters
from piezofmu.physics import (CompliantContact, ContactPoint, hunt_crossley_restitution,
                              hysteresis_factor)
from piezofmu.run.simulation import simulate
from piezofmu.packaging.ssp import COMPONENTS, SSC, SSD, SSV, contact_parameters, export_ssp

ROOT = Path(__file__).resolve().parent.parent
FMI2_ERROR = 3
K, N, E, GAP = 1.0e6, 1.5, 0.6, 1.0e-3
CONTACT = dict(stiffness=K, exponent=N, restitution=E, rest_gap=GAP)


def tips(d, rate):
    """Inputs that put the tips at penetration d (m) closing at ``rate`` (m/s)."""
    return dict(z_lower=GAP + d + 2.0e-4, zdot_lower=rate + 0.01, z_upper=2.0e-4,
                zdot_upper=0.01)


def hunt_crossley(d, rate, u0, k=K, n=N, e=E):
    return max(k * d**n * (1.0 + hysteresis_factor(e) / u0 * rate), 0.0)


# --- physics -----------------------------------------------------------------------------

@pytest.mark.parametrize("e", [0.05, 0.3, 0.6, 0.9, 0.999])
def test_hysteresis_factor_solves_the_exact_relation(e):
    alpha = hysteresis_factor(e)
    assert 0.0 < alpha < 1.0 / e
    # ill-conditioned in this direction as alpha -> 1/e (small e): d/d alpha ~ e/(1 - alpha e)
    assert alpha * (1 + e) == pytest.approx(math.log((1 + alpha) / (1 - alpha * e)), rel=1e-6)
    assert hunt_crossley_restitution(alpha) == pytest.approx(e, rel=1e-9)
    assert hysteresis_factor(1.0) == 0.0
    if e > 0.99:       # Hunt and Crossley's approximation alpha = 3(1 - e)/2 for e -> 1
        assert alpha == pytest.approx(1.5 * (1 - e), rel=2e-3)


@pytest.mark.parametrize("bad", [dict(stiffness=0.0), dict(exponent=0.5),
                                 dict(restitution=0.0), dict(restitution=1.2),
                                 dict(rest_gap=-1e-3), dict(min_approach_speed=0.0)])
def test_compliant_contact_rejects(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        CompliantContact(**{**CONTACT, **bad})


def two_mass_collision(contact, m1, m2, u, *, max_step):
    """solve_ivp of a free lower mass m1 (speed u) striking a resting upper mass m2, the
    force from ``contact`` with u0 latched at onset; returns (velocities after, duration)."""
    state = {"u0": None}

    def rhs(t, y):
        point = contact.point(y[0], y[1], y[2], y[3])
        u0 = contact.approach_speed(point, state["u0"])
        f = contact.force(point, u0)
        return [y[1], -f / m1, y[3], f / m2]

    def onset(t, y):
        return contact.point(*y).penetration
    onset.terminal, onset.direction = True, 1

    def separation(t, y):
        return contact.point(*y).penetration
    separation.terminal, separation.direction = True, -1

    y0 = [contact.rest_gap - 1e-7, u, 0.0, 0.0]
    first = solve_ivp(rhs, [0, 1], y0, events=onset, rtol=1e-12, atol=1e-15)
    t0, y1 = first.t_events[0][0], first.y_events[0][0]
    state["u0"] = contact.approach_speed(ContactPoint(1e-300, y1[1] - y1[3]), None)
    second = solve_ivp(rhs, [t0, t0 + 1], y1, events=separation,
                       rtol=1e-11, atol=1e-15, max_step=max_step)
    t1, y2 = second.t_events[0][0], second.y_events[0][0]
    return (y2[1], y2[3]), t1 - t0


@pytest.mark.parametrize("n, e", [(1.5, 0.6), (1.0, 0.6), (1.5, 0.3), (1.5, 0.9)])
def test_single_collision_restitution_is_the_configured_one(n, e):
    m1, m2, u = 5.0e-4, 2.0e-3, 0.2
    contact = CompliantContact(**{**CONTACT, "exponent": n, "restitution": e})
    mu = m1 * m2 / (m1 + m2)
    elastic = contact.contact_duration(mu, u)
    (v1, v2), duration = two_mass_collision(contact, m1, m2, u, max_step=elastic / 2000)
    assert (v2 - v1) / u == pytest.approx(e, abs=1e-6)            # exact relation: tight
    assert m1 * v1 + m2 * v2 == pytest.approx(m1 * u, rel=1e-9)     # momentum
    assert elastic < duration < 3 * elastic                        # damped: longer
    if n == 1.0:
        assert elastic == pytest.approx(math.pi * math.sqrt(mu / K), rel=1e-12)


def test_closed_form_damping_models_are_further_off():
    """Why the exact alpha(e) and not a closed form (docstring of compliant_contact)."""
    e = 0.6
    flores = hunt_crossley_restitution(8 * (1 - e) / (5 * e))
    hunt = hunt_crossley_restitution(1.5 * (1 - e))
    assert flores == pytest.approx(0.577, abs=1e-3) and hunt == pytest.approx(0.712, abs=1e-3)


# --- the ContactForce FMU alone ----------------------------------------------------------

def forces(inst):
    f_upper, f_lower = inst.get("f_upper", "f_lower")
    assert f_lower == -f_upper
    return f_upper


def test_force_law_gate_and_latched_speed(instantiate):
    inst = instantiate("ContactForce", **CONTACT, extrapolate_inputs=False)
    alpha = hysteresis_factor(E)
    assert forces(inst) == 0.0                              # apart at rest (gap 1 mm)
    inst.set(**tips(-1e-6, 0.2))
    assert forces(inst) == 0.0 and inst.get("penetration") == pytest.approx(-1e-6, abs=1e-15)

    d, u = 2.0e-5, 0.2                                      # onset: u0 = current rate
    inst.set(**tips(d, u))
    assert inst.get("penetration") == pytest.approx(d, rel=1e-9)
    assert inst.get("penetration_rate") == pytest.approx(u, rel=1e-12)
    assert forces(inst) == pytest.approx(K * d**N * (1 + alpha), rel=1e-9)
    inst.step(1e-6)                                         # latches u0 = 0.2
    inst.set(**tips(3e-5, 0.05))
    assert forces(inst) == pytest.approx(hunt_crossley(3e-5, 0.05, u), rel=1e-9)
    inst.step(1e-6)
    inst.set(**tips(3e-5, -0.1))                             # restitution phase
    assert forces(inst) == pytest.approx(hunt_crossley(3e-5, -0.1, u), rel=1e-9)
    inst.set(**tips(1e-6, -1.5 * u / alpha))                 # would pull: clipped
    assert forces(inst) == 0.0

    inst.set(engaged=False)                                  # gate closed
    assert forces(inst) == 0.0
    inst.step(1e-6)                                          # ... ends the contact
    inst.set(engaged=True)
    inst.set(**tips(1e-5, 0.1))                              # a new contact: new u0
    assert forces(inst) == pytest.approx(K * 1e-5**N * (1 + alpha), rel=1e-9)
    inst.step(1e-6)
    inst.set(**tips(-1e-7, 0.1))                             # separated
    assert forces(inst) == 0.0
    inst.step(1e-6)
    inst.set(**tips(1e-5, 1e-5))                             # grazing: u0 = min speed
    assert forces(inst) == pytest.approx(hunt_crossley(1e-5, 1e-5, 1e-3), rel=1e-9)


def test_linear_law_and_outputs_extrapolated_over_a_step(instantiate):
    inst = instantiate("ContactForce", **{**CONTACT, "exponent": 1.0})
    d, u, h = 1.0e-5, 0.1, 2.0e-5
    inst.set(**tips(d, u))
    assert forces(inst) == pytest.approx(K * d * (1 + hysteresis_factor(E)), rel=1e-9)
    inst.step(h)            # inputs not set again: extrapolated from the time they were set
    assert inst.get("penetration") == pytest.approx(d + h * u, rel=1e-9)
    assert forces(inst) == pytest.approx(hunt_crossley(d + 1.5 * h * u, u, u, n=1.0), rel=1e-9)
    inst.set(**tips(d, -u))       # set at the FMU's time: the forces lead by h/2
    assert inst.get("penetration") == pytest.approx(d, rel=1e-9)
    assert forces(inst) == pytest.approx(hunt_crossley(d - 0.5 * h * u, -u, u, n=1.0),
                                         rel=1e-9)


def test_fmu_collision_of_two_masses_restitution(instantiate):
    """The FMU as the force element of two free masses, fixed step h, the masses moved
    exactly under the force held over each step (what a beam FMU does with f_contact)."""
    m1, m2, u = 5.0e-4, 2.0e-3, 0.2
    contact = CompliantContact(**CONTACT)
    mu = m1 * m2 / (m1 + m2)
    h = contact.contact_duration(mu, u) / 400
    (v1_ref, v2_ref), _ = two_mass_collision(contact, m1, m2, u, max_step=h / 4)

    inst = instantiate("ContactForce", **CONTACT)
    x = np.array([GAP - 2 * h * u, u, 0.0, 0.0])     # z1, v1, z2, v2
    in_contact = False
    for _ in range(100_000):
        inst.set(z_lower=x[0], zdot_lower=x[1], z_upper=x[2], zdot_upper=x[3])
        f = inst.get("f_upper")
        inst.step(h)
        a1, a2 = -f / m1, f / m2
        x = np.array([x[0] + h * x[1] + 0.5 * h * h * a1, x[1] + h * a1,
                      x[2] + h * x[3] + 0.5 * h * h * a2, x[3] + h * a2])
        penetration = x[0] - x[2] - GAP
        in_contact = in_contact or penetration > 0
        if in_contact and penetration < 0 and f == 0.0:
            break
    restitution = (x[3] - x[1]) / u
    assert restitution == pytest.approx(E, abs=1e-2)
    assert x[1] == pytest.approx(v1_ref, abs=1e-2 * u) and x[3] == pytest.approx(v2_ref,
                                                                                abs=1e-2 * u)


def test_state_round_trip(instantiate):
    inst = instantiate("ContactForce", **CONTACT)
    inst.set(**tips(1e-5, 0.2))
    inst.step(1e-6)                                 # latched u0 = 0.2
    saved = inst.get_state()
    inst.set(**tips(2e-5, -0.1))
    inst.step(1e-6)
    after = inst.get("f_upper", "penetration")
    inst.set(**tips(-1e-5, -0.1))
    inst.step(1e-6)                                 # separated: latch cleared
    inst.set_state(saved)
    inst.set(**tips(2e-5, -0.1))
    inst.step(1e-6)
    assert inst.get("f_upper", "penetration") == after
    inst.free_state(saved)


def test_state_saved_right_after_a_set_holds_the_outputs_of_those_inputs(instantiate):
    """The outputs follow a set when they are read or the state is saved: a state saved
    before any read restores the forces of the inputs set before it."""
    inst = instantiate("ContactForce", **CONTACT, extrapolate_inputs=False)
    d, u = 2.0e-5, 0.2
    inst.set(**tips(d, u))
    saved = inst.get_state()                       # no read since the set
    inst.set(**tips(-1e-5, 0.1))
    assert forces(inst) == 0.0
    inst.set_state(saved)
    assert forces(inst) == pytest.approx(K * d**N * (1 + hysteresis_factor(E)), rel=1e-9)
    assert inst.get("penetration") == pytest.approx(d, rel=1e-9)
    inst.free_state(saved)


BAD = [({"stiffness": 0.0}, "stiffness", "(0, inf)"),
       ({"restitution": 0.0}, "restitution", "(0, 1]"),
       ({"restitution": 1.5}, "restitution", "(0, 1]"),
       ({"exponent": 0.5}, "exponent", "[1, inf)"),
       ({"rest_gap": -1e-3}, "rest_gap", "[0, inf)"),
       ({"min_approach_speed": 0.0}, "min_approach_speed", "(0, inf)"),
       ({"output_lead": -0.5}, "output_lead", "[0, inf)")]


@pytest.mark.parametrize("parameters, name, allowed", BAD, ids=[b[1] + str(list(b[0].values())[0])
                                                                 for b in BAD])
def test_bad_parameter_is_fmi2error(instantiate, parameters, name, allowed):
    with pytest.raises(FmuError) as caught:
        instantiate("ContactForce", **parameters)
    message = " ".join(caught.value.messages)
    assert name in message and allowed in message, message
    assert caught.value.call == "exitInitializationMode"
    assert caught.value.__context__.status == FMI2_ERROR


# --- the SSP archive ---------------------------------------------------------------------

BOUNCE = ROOT / "examples" / "model1_bounce.toml"
CONTROLLED = ROOT / "tests" / "data" / "model2_resonance.toml"
STOP = 0.3


def libcosim_run(path, stop, step, series_of=(), last_of=()):
    """Run an SSP in libcosim; returns (times, {(component, variable): samples},
    {(component, variable): last value}, index, refs)."""
    cosim = pytest.importorskip("libcosimpy.CosimExecution")
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    execution = cosim.CosimExecution.from_ssp_file(str(path))
    index = {info.name.decode(): info.index for info in execution.slave_infos()}
    refs = {name: {v.name.decode(): (v.reference, v.type)
                   for v in execution.slave_variables(i)} for name, i in index.items()}
    n_steps = int(round(stop / step))
    series = CosimObserver.create_time_series(buffer_size=n_steps + 16)
    last = CosimObserver.create_last_value()
    assert execution.add_observer(series) and execution.add_observer(last)
    for component, variable in series_of:
        assert series.start_time_series(index[component], refs[component][variable][0],
                                        CosimVariableType.REAL)
    assert execution.simulate_until(int(round(stop * 1e9)))
    samples, times = {}, None
    for component, variable in series_of:
        # from_step=1: libcosimpy trims its arrays by counting step numbers equal to 0
        times, steps, values = series.time_series_real_samples(
            index[component], refs[component][variable][0], from_step=1,
            sample_count=n_steps + 8)
        assert len(values) == n_steps and steps[-1] == n_steps
        samples[(component, variable)] = np.array(values)
    readers = {CosimVariableType.REAL.value: last.last_real_values,
               CosimVariableType.BOOLEAN.value: last.last_boolean_values,
               CosimVariableType.STRING.value: last.last_string_values}
    values = {}
    for component, variable in last_of:
        reference, kind = refs[component][variable]
        (value,) = readers[kind](index[component], [reference])
        values[(component, variable)] = value.decode() if isinstance(value, bytes) else value
    del series, last, execution                # free the instances here, not at exit
    gc.collect()
    return (None if times is None else np.array(times) * 1e-9), samples, values


def test_archive_layout_and_namespaces(fmu_dir, tmp_path):
    config = load_config(CONTROLLED)
    path = export_ssp(config, tmp_path / "h.ssp", fmu_dir=fmu_dir, step_size=1e-5)
    with zipfile.ZipFile(path) as archive:
        names = archive.namelist()
        root = ET.fromstring(archive.read("SystemStructure.ssd"))
        for model in COMPONENTS.values():
            assert archive.read(f"resources/{model}.fmu") == (fmu_dir / f"{model}.fmu").read_bytes()
    assert sorted(names) == sorted(["SystemStructure.ssd",
                                    *(f"resources/{m}.fmu" for m in COMPONENTS.values())])
    assert root.tag == f"{{{SSD}}}SystemStructureDescription" and root.get("version") == "1.0"
    components = root.findall(f"{{{SSD}}}System/{{{SSD}}}Elements/{{{SSD}}}Component")
    assert {c.get("name"): c.get("source") for c in components} == {
        k: f"resources/{m}.fmu" for k, m in COMPONENTS.items()}
    connections = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
                    c.get("endConnector"))
                   for c in root.iter(f"{{{SSD}}}Connection")}
    assert ("controller", "engaged", "contact", "engaged") in connections
    assert ("contact", "f_upper", "piezo", "f_contact") in connections
    assert len(connections) == 8
    sets = root.iter(f"{{{SSV}}}ParameterSet")
    assert all(s.get("version") == "1.0" for s in sets)
    assert root.find(f"{{{SSD}}}Units/{{{SSC}}}Unit[@name='N']") is not None
    fixed = root.find(f"{{{SSD}}}DefaultExperiment/{{{SSD}}}Annotations/{{{SSC}}}Annotation/"
                      "{http://opensimulationplatform.com/SSP/OSPAnnotations}Algorithm/"
                      "{http://opensimulationplatform.com/SSP/OSPAnnotations}"
                      "FixedStepAlgorithm")
    assert float(fixed.get("baseStepSize")) == 1e-5
    # deterministic: the same config gives the same bytes
    again = export_ssp(config, tmp_path / "again.ssp", fmu_dir=fmu_dir, step_size=1e-5)
    assert again.read_bytes() == path.read_bytes()

    bounce = export_ssp(load_config(BOUNCE), tmp_path / "b.ssp", fmu_dir=fmu_dir)
    with zipfile.ZipFile(bounce) as archive:
        text = archive.read("SystemStructure.ssd").decode()
    assert 'startConnector="engaged"' not in text          # no gate: engaged stays true
    pluck = load_config(ROOT / "examples" / "model3_pluck.toml")
    with pytest.raises(ValueError, match="pluck"):
        export_ssp(pluck, tmp_path / "p.ssp", fmu_dir=fmu_dir)


def test_libcosim_applies_every_parameter_binding(fmu_dir, tmp_path):
    """Reals, Booleans and Strings (libcosim's SSP parser reads ssv:Real, ssv:Boolean,
    ssv:String) reach the FMUs; some are set away from their start values to be sure."""
    config = load_config(CONTROLLED, {"piezo.backward_coupling": False,
                                      "driving_beam.base_excited": True,
                                      "driving_beam.model": "euler_bernoulli"})
    path = export_ssp(config, tmp_path / "params.ssp", fmu_dir=fmu_dir, step_size=1e-4)
    expected = fmu_parameters(config)
    expected["contact"] = contact_parameters(config)
    checked = [(c, name) for c, values in expected.items() for name in values]
    _, _, values = libcosim_run(path, 2e-3, 1e-4, last_of=checked + [("contact", "engaged")])
    for (component, name) in checked:
        want = expected[component][name]
        assert values[(component, name)] == (pytest.approx(want, rel=1e-15)
                                             if isinstance(want, float) else want), name
    assert values[("piezo", "backward_coupling")] is False
    assert values[("driving", "model")] == "euler_bernoulli"
    assert values[("piezo", "parameters_from")] == "geometry"


@pytest.fixture(scope="module")
def reference(fmu_dir):
    """The orchestrator on examples/model1_bounce.toml, 0.3 s."""
    return simulate(load_config(BOUNCE, {"simulation.stop_time_s": STOP}), fmu_dir=fmu_dir)


def onsets(t, d):
    """Times where d crosses 0 upward, linearly interpolated between samples."""
    i = np.nonzero((d[:-1] <= 0.0) & (d[1:] > 0.0))[0]
    return t[i] + (t[i + 1] - t[i]) * (-d[i]) / (d[i + 1] - d[i])


#: (k_c in N/m^1.5, communication step in s): about 25-40 steps per contact
CONVERGENCE = [(1.0e6, 2.0e-5), (1.0e7, 8.0e-6), (1.0e8, 4.0e-6)]


def test_ssp_converges_to_the_orchestrator(fmu_dir, tmp_path, reference):
    config = load_config(BOUNCE, {"simulation.stop_time_s": STOP})
    t_ref = np.array([impact["t"] for impact in reference.impacts])
    p_ref = reference.summary["average_power_w"]
    assert len(t_ref) == 4 and p_ref > 0

    table = []
    for k, h in CONVERGENCE:
        path = export_ssp(config, tmp_path / f"k{k:g}.ssp", fmu_dir=fmu_dir,
                          contact_stiffness=k, step_size=h)
        t, samples, last = libcosim_run(
            path, STOP, h, series_of=[("driving", "z"), ("piezo", "z"), ("contact", "f_upper")],
            last_of=[("piezo", "energy")])
        d = samples[("driving", "z")] - samples[("piezo", "z")] - config["contact"]["gap_m"]
        t_on = onsets(np.concatenate([[0.0], t]), np.concatenate([[-GAP], d]))
        assert len(t_on) == len(t_ref), (k, t_on, t_ref)
        assert np.all(samples[("contact", "f_upper")] >= 0.0)
        power = last[("piezo", "energy")] / STOP
        table.append((k, h, t_on[0] - t_ref[0], np.max(np.abs(t_on - t_ref)),
                      (power - p_ref) / p_ref))
    print("\nk_c, step, first impact error (s), max impact time error (s), power error")
    for row in table:
        print("%8.0e %8.1e %+10.2e %10.2e %+9.4f" % row)

    first, worst, power = (np.abs([row[i] for row in table]) for i in (2, 3, 4))
    # the first impact happens before any contact: only the onset detection differs
    assert np.all(first < 1e-7)
    assert np.all(np.diff(worst) < 0), worst
    assert np.all(np.diff(power) < 0), power
    assert worst[-1] < 2e-4 and power[-1] < 0.01


def test_controlled_gate_reaches_the_contact(fmu_dir, tmp_path):
    """Mode 'controlled': the controller's engaged output gates the contact. With a late
    engage offset the gate is open only around the first impact (t = 0.031 s) and closed
    when the tips overlap again (t = 0.050 s): the orchestrator has one impact, and so
    has libcosim, where the tips then pass through each other without a force."""
    stop, k, h = 0.07, 1.0e7, 8.0e-6
    config = load_config(CONTROLLED, {"simulation.stop_time_s": stop,
                                      "controller.engage_offset_m": 3.9e-3})
    reference = simulate(config, fmu_dir=fmu_dir)
    assert [round(i["t"], 4) for i in reference.impacts] == [0.0308]
    path = export_ssp(config, tmp_path / "controlled.ssp", fmu_dir=fmu_dir,
                      contact_stiffness=k, step_size=h)
    t, samples, last = libcosim_run(path, stop, h, series_of=[("contact", "f_upper"),
                                                               ("contact", "penetration")],
                                    last_of=[("piezo", "energy"), ("contact", "engaged")])
    force, d = samples[("contact", "f_upper")], samples[("contact", "penetration")]
    pushing = force > 0.0
    starts = t[1:][pushing[1:] & ~pushing[:-1]]
    assert len(starts) == 1 and starts[0] == pytest.approx(reference.impacts[0]["t"], abs=2 * h)
    overlap = onsets(t, d)
    assert len(overlap) == 2 and overlap[1] == pytest.approx(0.050, abs=1e-3)
    assert np.all(force[t > overlap[1] - 1e-3] == 0.0)         # gate closed
    assert last[("contact", "engaged")] is False
    power = last[("piezo", "energy")] / stop
    assert power == pytest.approx(reference.summary["average_power_w"], rel=0.02)


def test_libcosim_steps_in_the_calling_thread_as_with_a_worker_thread(fmu_dir, tmp_path):
    """The export's numWorkerThreads="0" (every FMU call in the thread that steps: no Python
    thread state made and freed per call) gives the run a worker thread gives, bit for bit,
    through the first impact (t = 0.031 s)."""
    stop, k, h = 0.035, 1.0e7, 8.0e-6
    config = load_config(BOUNCE, {"simulation.stop_time_s": stop})
    runs = {}
    for threads in (0, 1):
        path = export_ssp(config, tmp_path / f"t{threads}.ssp", fmu_dir=fmu_dir,
                          contact_stiffness=k, step_size=h, worker_threads=threads)
        with zipfile.ZipFile(path) as archive:
            text = archive.read("SystemStructure.ssd").decode()
        assert f'numWorkerThreads="{threads}"' in text
        runs[threads] = libcosim_run(path, stop, h, series_of=[("driving", "z"),
                                                               ("contact", "f_upper")],
                                     last_of=[("piezo", "energy")])
    default = export_ssp(config, tmp_path / "default.ssp", fmu_dir=fmu_dir,
                         contact_stiffness=k, step_size=h)
    assert default.read_bytes() == (tmp_path / "t0.ssp").read_bytes()
    (t0, inline, last0), (t1, pooled, last1) = runs[0], runs[1]
    assert np.array_equal(t0, t1)
    assert np.max(inline[("contact", "f_upper")]) > 0.0        # the impact is in the run
    for key in inline:
        assert np.array_equal(inline[key], pooled[key]), key
    assert last0 == last1 and last0[("piezo", "energy")] > 0.0
