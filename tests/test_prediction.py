"""Event prediction from the beams' output derivatives (cosim/prediction.py).

* the beam FMUs' fmi2GetRealOutputDerivatives of z and zdot (orders 1..7, declared as
  maxOutputDerivativeOrder) are exact: they satisfy the lumped oscillator's equation
  m z'' + c z' + k z = F order by order, and agree with finite differences of the
  derivatives the FMU gives after a real (exact) step; orders beyond 7 are refused;
* the master's predicted steps give the impact times of today's search (no derivatives) to
  1e-12 s on issue 13's impact-rich run, and of the exact event-driven reference, without
  the search's rollbacks;
* at steps too long for the series (model I at 10 ms) it is read only where it can
  take the step, with the exact reference's impacts;
* an FMU whose model description declares no output derivatives makes the master fall
  back to the search, with the same impacts.
"""
import math
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from impact_rich import assert_exact_impact_times, short_config
from impact_rich import run as run_config
from piezofmu.analysis.system import CoupledSystem
from piezofmu.analysis.trajectory import EventSimulation
from piezofmu.cosim import prediction
from piezofmu.cosim.instance import FmuError
from piezofmu.run.config import load_config
from piezofmu.run.wiring import fmu_parameters

ORDER = 7
MODEL1 = Path(__file__).resolve().parent.parent / "examples" / "model1_bounce.toml"


def run(fmu_dir, predict=True):
    return run_config(fmu_dir, short_config(**{"simulation.predict_events": predict}))


@pytest.fixture(scope="module")
def predicted(fmu_dir):
    return run(fmu_dir)


@pytest.fixture(scope="module")
def searched(fmu_dir):
    """The same run with prediction switched off (the default): the search alone."""
    return run(fmu_dir, predict=False)


def test_beam_declares_its_derivative_order(instantiate):
    beam = instantiate("DrivingBeam")
    assert beam.max_output_derivative_order == ORDER
    beam.step(1e-3)
    assert len(beam.output_derivatives("z", ORDER)) == ORDER
    for order in (ORDER + 1, 14, 15):     # 8 and above travel as negative C ints
        with pytest.raises(FmuError, match=f"no derivative of order "
                                           f"{order if 1 <= order <= 14 else 'out of 1..14'} "
                                           f"for z"):
            beam.output_derivatives("z", order)


def test_derivatives_satisfy_the_oscillator_equation(instantiate):
    """Lumped driving beam with a fixed base: m z'' = F - c z' - k z for every order
    (F held: its derivatives vanish), and zdot's derivatives are z's shifted by one."""
    m, k, zeta, force = 2e-3, 12.0, 0.02, 3e-3
    beam = instantiate("DrivingBeam", model="lumped", mass=m, stiffness=k,
                       damping_ratio=zeta, base_excited=False, base_amplitude=0.0,
                       z_start=1.5e-3, zdot_start=-0.2)
    beam.step(7e-3)
    beam.set(f_contact=force)
    z, zdot = beam.get("z", "zdot")
    dz = [z] + beam.output_derivatives("z", ORDER)
    dv = beam.output_derivatives("zdot", ORDER)
    c = 2.0 * zeta * math.sqrt(k * m)
    assert dz[1] == pytest.approx(zdot, rel=1e-13)
    assert dv[:-1] == pytest.approx(dz[2:], rel=1e-12)
    assert m * dz[2] == pytest.approx(force - c * dz[1] - k * dz[0], rel=1e-12)
    for n in range(3, ORDER + 1):
        assert m * dz[n] == pytest.approx(-c * dz[n - 1] - k * dz[n - 2], rel=1e-12)


def test_derivatives_after_restoring_a_state_of_other_parameters(instantiate):
    """fmi2SetFMUstate with a state saved under other parameters rebuilds the model; the
    derivatives then follow the restored stiffness (m z'' = -k z), not the one they were
    last computed with."""
    common = dict(model="lumped", mass=1e-3, damping_ratio=0.0, base_excited=False,
                  base_amplitude=0.0, z_start=1e-3, zdot_start=0.0)
    stiff = instantiate("DrivingBeam", stiffness=40.0, **common)
    soft = instantiate("DrivingBeam", stiffness=10.0, **common)
    assert soft.output_derivatives("zdot", 1)[0] == pytest.approx(-10.0, rel=1e-12)
    data = stiff.serialize(stiff.get_state())
    soft.set_state(soft.deserialize(data, 0.0))
    assert soft.output_derivatives("zdot", 1)[0] == pytest.approx(-40.0, rel=1e-12)


def test_derivatives_match_finite_differences_of_a_step(instantiate):
    """Piezo bimorph (coupled to its load): d/dt of each derivative, by Richardson's
    extrapolation of forward differences over two exact steps (error O(delta^2), about
    (lambda delta)^2 / 6 ~ 1e-10 relative here), is the next derivative."""
    params = fmu_parameters(short_config())["piezo"]
    piezo = instantiate("PiezoBimorph", **params)
    piezo.set(impulse=2e-4)
    piezo.step(1.3e-3)

    def derivatives():
        return [piezo.get("z")] + piezo.output_derivatives("z", ORDER)
    start, state = derivatives(), piezo.get_state()
    delta = 1e-7
    piezo.step(delta)
    far = derivatives()
    piezo.set_state(state)
    piezo.step(delta / 2)
    near = derivatives()
    piezo.free_state(state)
    for n in range(ORDER):
        extrapolated = (4.0 * (near[n] - start[n]) - (far[n] - start[n])) / delta
        assert extrapolated == pytest.approx(start[n + 1], rel=1e-8), n


def test_predicted_impacts_are_the_searched_ones(predicted, searched):
    assert predicted.summary["statistics"]["predicted_steps"] > 0
    assert searched.summary["statistics"]["predicted_steps"] == 0
    ours, theirs = predicted.impacts["t"], searched.impacts["t"]
    assert len(ours) == len(theirs) >= 15
    assert np.max(np.abs(ours - theirs)) < 1e-12
    # without the search's rollbacks: at most the chatter probes
    assert predicted.summary["statistics"]["rollbacks"] < \
        0.2 * searched.summary["statistics"]["rollbacks"]


def test_predicted_impacts_match_the_exact_reference(predicted):
    assert_exact_impact_times(predicted)


def test_long_steps_read_the_series_only_where_it_can_take_the_step(fmu_dir, monkeypatch):
    """Model I at 10 ms: the bimorph turns about 7 radians a step, so the series cannot
    keep a step open; the master does not read it where it would only end the step short
    of h far from a contact (the search takes those steps): almost every read makes a
    predicted step (measured 129 of 134; 129 of 249 before), and the impacts are the exact
    reference's."""
    reads = []
    read_window = prediction.PredictedSteps._read_window
    predicted_step = prediction.PredictedSteps._predicted_step

    def reading(self, *args):
        reads.append(None)
        return read_window(self, *args)

    def step(self, h):
        count = len(reads)
        taken = predicted_step(self, h)
        if len(reads) > count:
            reads[-1] = taken
        return taken
    monkeypatch.setattr(prediction.PredictedSteps, "_read_window", reading)
    monkeypatch.setattr(prediction.PredictedSteps, "_predicted_step", step)
    config = load_config(MODEL1, {"simulation.predict_events": True,
                                  "simulation.stop_time_s": 2.0,
                                  "simulation.output_interval_s": 0.01,
                                  "simulation.max_step_s": 0.01})
    result = run_config(fmu_dir, config)
    assert len(reads) > 100 and reads.count(False) < 0.1 * len(reads)
    system = CoupledSystem(config)
    exact = EventSimulation(system).run(system.from_tips(0, 0, 0, 0, 0, 0), 0.0, 2.0)
    assert len(result.impacts) == len(exact.impacts) == 17
    assert np.max(np.abs(result.impacts["t"] - [i["t"] for i in exact.impacts])) < 1e-12


def _without_derivatives(source: Path, target: Path):
    """Copy an FMU, its model description declaring no output derivatives."""
    with zipfile.ZipFile(source) as archive:
        files = {name: archive.read(name) for name in archive.namelist()}
    xml = files["modelDescription.xml"].decode()
    assert f'maxOutputDerivativeOrder="{ORDER}"' in xml
    files["modelDescription.xml"] = xml.replace(
        f' maxOutputDerivativeOrder="{ORDER}"', "").encode()
    with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in files.items():
            archive.writestr(name, data)


def test_an_fmu_without_derivatives_falls_back_to_the_search(fmu_dir, tmp_path, predicted,
                                                            searched):
    for fmu in fmu_dir.glob("*.fmu"):
        if fmu.name == "DrivingBeam.fmu":
            _without_derivatives(fmu, tmp_path / fmu.name)
        else:
            shutil.copy(fmu, tmp_path / fmu.name)
    result = run(tmp_path)
    stats = result.summary["statistics"]
    assert stats["predicted_steps"] == 0
    assert stats["rollbacks"] == searched.summary["statistics"]["rollbacks"]
    assert np.max(np.abs(result.impacts["t"] - predicted.impacts["t"])) < 1e-12
