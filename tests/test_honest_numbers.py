"""Issue 11, points 1-4: physics that must not be violated silently.

1. an initial state with the tips overlapping is an error naming the [initial] keys and the
   overlap (bounce; controlled while engaged); a disengaged or pluck start runs and its
   contact only takes energy;
2. every run checks its energy ledger (closes to 1e-6 of its largest term, or a warning);
   backward_coupling = false carries its warning;
3. a non-finite state is an error naming the quantity and the time; summary.json stays JSON;
4. every number of the schema is bounded.
"""
import json
import math
import re
from pathlib import Path

import pytest
from cli_output import error_line

from piezofmu.cli import main
from piezofmu.physics.ledger import Ledger
from piezofmu.run import guards
from piezofmu.run.config import SCHEMA, ConfigError, load_config
from piezofmu.run.simulation import simulate
from piezofmu.studies.sweep.runners import _fmu_spec, run_point

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
BOUNCE = EXAMPLES / "model1_bounce.toml"
CONTROLLED = EXAMPLES.parent / "tests" / "data" / "model2_resonance.toml"
PLUCK = EXAMPLES / "model3_pluck.toml"
SHORT = {"simulation.stop_time_s": 0.3}


pytestmark = pytest.mark.usefixtures("use_session_fmus")


def ledger_of(result) -> Ledger:
    led = result.summary["energy_ledger"]
    return guards.run_ledger(led, led["initial_stored_j"], result.summary["energy_j"])


# --- 1. overlap at the start ---------------------------------------------------------------

def test_overlapped_start_is_an_error_naming_the_keys(tmp_path, capsys):
    """driving_z_m = 3 mm with a 1 mm gap: the tips start 2 mm into each other."""
    code = main(["simulate", str(BOUNCE), "--out", str(tmp_path / "o"),
                 "--set", "initial.driving_z_m=0.003"])
    line = error_line(capsys)
    assert code == 2
    assert "[initial] piezo_z_m" in line and "driving_z_m" in line and "contact.gap_m" in line
    assert "by 0.002 m" in line
    assert not (tmp_path / "o" / "summary.json").exists()


def test_touching_start_is_allowed():
    """g(0) = 0 exactly: the tips touch, they do not overlap."""
    config = load_config(BOUNCE, {"initial.driving_z_m": 0.001})
    assert guards.initial_gap(config) == 0.0


def test_controlled_start_overlapped_while_engaged_is_an_error():
    engaged = {"controller.engage_offset_m": -1e-3, "initial.driving_z_m": 0.002}
    with pytest.raises(ConfigError, match="by 0.001 m while the controller is engaged"):
        load_config(CONTROLLED, engaged)


@pytest.mark.parametrize("path, overrides", [
    (CONTROLLED, {"initial.driving_z_m": 0.002}),             # disengaged at the start
    (PLUCK, {"initial.driving_z_m": 0.003, "piezo.backward_coupling": True}),
    (PLUCK, {"initial.driving_z_m": 0.003, "initial.driving_zdot_m_per_s": -0.5,
             "piezo.backward_coupling": True}),
], ids=["controlled-disengaged", "pluck-past", "pluck-past-returning"])
def test_allowed_overlapped_starts_take_energy_only(fmu_dir, path, overrides):
    """Starts past the bimorph's tip that are legal: the contact does negative net work
    (restitution losses) and the ledger closes."""
    result = simulate(load_config(path, {**SHORT, **overrides}), fmu_dir=fmu_dir)
    assert result.error is None and result.summary["impacts"] > 0
    ledger = ledger_of(result)
    assert ledger.work_contact < 0.0
    assert ledger.closes(), ledger
    assert result.summary["warnings"] == []


# --- 2. the energy ledger ------------------------------------------------------------------

def test_ledger_residual_is_the_balance():
    """work_base + work_contact = dE_stored + dissipated + harvested, with exact numbers."""
    closed = Ledger(work_base=1.0, work_contact=-0.25, stored_change=0.25, dissipated=0.3,
                    harvested=0.2)
    assert closed.residual == 0.0 and closed.closes()
    assert guards.ledger_warnings(closed, True) == []
    open_ = Ledger(1.0, -0.25, 0.25, 0.3, 0.3)
    assert open_.residual == pytest.approx(-0.1) and not open_.closes()
    [warning] = guards.ledger_warnings(open_, True)
    assert "does not close: imbalance -0.1 J" in warning
    creating = Ledger(1.0, 0.5, 1.0, 0.3, 0.2)
    assert creating.closes() and creating.contact_creates_energy()
    assert "contact did 0.5 J" in guards.ledger_warnings(creating, True)[0]
    nan = Ledger(1.0, math.nan, 0.0, 0.0, 0.0)
    assert guards.ledger_warnings(nan, True) == ["energy ledger is not finite"]


@pytest.mark.parametrize("path", [BOUNCE, CONTROLLED], ids=lambda p: p.stem)
def test_runs_report_a_closed_ledger(fmu_dir, path):
    result = simulate(load_config(path, SHORT), fmu_dir=fmu_dir)
    ledger = ledger_of(result)
    assert ledger.relative(ledger.residual) <= 1e-9     # measured: ~1e-13
    assert result.summary["energy_ledger"]["imbalance_j"] == ledger.residual
    assert result.summary["warnings"] == []


def test_a_contact_that_makes_energy_is_warned(fmu_dir, monkeypatch):
    """A master whose impacts return 1.5 times the approach speed (e = 1.5 > 1)."""
    from piezofmu.cosim import master
    from piezofmu.cosim.contact import restitution_impulse

    def too_elastic(vd, vp, md, mp, e, direction=1.0):
        return restitution_impulse(vd, vp, md, mp, 1.5 if e > 0 else e, direction)
    monkeypatch.setattr(master, "restitution_impulse", too_elastic)
    result = simulate(load_config(BOUNCE, SHORT), fmu_dir=fmu_dir)
    ledger = ledger_of(result)
    assert ledger.contact_creates_energy() and ledger.closes()
    assert any(w.startswith("the contact did ") for w in result.summary["warnings"])


def test_backward_coupling_off_is_warned_everywhere(fmu_dir, tmp_path, capsys):
    """model3_pluck.toml with backward_coupling = false: the load does not damp the bimorph, so the harvest is not bounded
    by the mechanical work: the ledger does not close, and the run says so."""
    out = tmp_path / "pluck"
    assert main(["simulate", str(PLUCK), "--out", str(out), "-q", "--set",
                 "simulation.stop_time_s=0.3", "--set", "piezo.backward_coupling=false"]) == 0
    err = capsys.readouterr().err
    assert f"piezofmu: warning: {guards.BACKWARD_COUPLING_WARNING}" in err
    summary = json.loads((out / "summary.json").read_text())
    assert guards.BACKWARD_COUPLING_WARNING in summary["warnings"]
    led = summary["energy_ledger"]
    off = guards.run_ledger(led, led["initial_stored_j"], summary["energy_j"])
    assert not off.closes()
    # the same run with the coupling on closes and is not warned
    on = simulate(load_config(PLUCK, {**SHORT, "piezo.backward_coupling": True}),
                  fmu_dir=fmu_dir)
    assert ledger_of(on).closes() and on.summary["warnings"] == []
    # a sweep row and its plot carry it too
    row = run_point(load_config(PLUCK, {"simulation.stop_time_s": 0.05,
                                        "piezo.backward_coupling": False}), _fmu_spec(fmu_dir))
    assert guards.BACKWARD_COUPLING_WARNING in row["warnings"]


# --- 3. non-finite states ------------------------------------------------------------------

@pytest.mark.parametrize("key, value", [("initial.driving_zdot_m_per_s", 1e200),
                                        ("initial.voltage_v", 1e300),
                                        ("piezo.coupling_n_per_v", 1e300)])
def test_huge_inputs_are_refused(tmp_path, capsys, key, value):
    code = main(["simulate", str(BOUNCE), "--out", str(tmp_path), "--set", f"{key}={value}"])
    assert code == 2 and key in error_line(capsys)


def _unchecked(overrides):
    """A config past validation (as a hand-made dict would be): the run must catch it."""
    config = load_config(BOUNCE, {"simulation.stop_time_s": 0.05,
                                  "piezo.parameters_from": "values", "piezo.mass_kg": 0.002,
                                  "piezo.stiffness_n_per_m": 1150.0,
                                  "piezo.coupling_n_per_v": -0.0023,
                                  "piezo.capacitance_f": 4.1e-8})
    for dotted, value in overrides.items():
        section, name = dotted.split(".")
        config[section][name] = value
    return config


@pytest.mark.parametrize("key, value, first", [
    ("initial.voltage_v", 1e300, r"piezo\.energy became (nan|inf) at t = 0\.0005 s"),
    ("initial.driving_zdot_m_per_s", 1e200, r"driving\.energy_stored became inf at t = ")])
def test_non_finite_state_ends_the_run_naming_it(fmu_dir, tmp_path, key, value, first):
    out = tmp_path / "run"
    result = simulate(_unchecked({key: value}), out_dir=out, fmu_dir=fmu_dir)
    assert re.match(first, result.error), result.error
    text = (out / "summary.json").read_text()
    summary = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in summary.json"))
    assert summary["complete"] is False and summary["error"] == result.error
    row = run_point(_unchecked({key: value}), _fmu_spec(fmu_dir))
    assert re.match(first, row["error"])
    assert all(v is None or math.isfinite(v) for k, v in row.items()
               if k in ("average_power_w", "energy_j", "peak_voltage_v"))


# --- 4. bounds -----------------------------------------------------------------------------

def test_every_number_is_bounded():
    unbounded = [f"{section}.{name}" for section, keys in SCHEMA.items()
                 for name, key in keys.items()
                 if key.kind is float and (key.low is None or key.high is None)]
    assert unbounded == []


@pytest.mark.parametrize("key, value, span", [
    ("excitation.amplitude_m", 1e3, "[0.0, 0.2]"),
    ("simulation.event_tolerance_s", 1.0, "[1e-15, 1e-06]"),
    ("driving_beam.mass_kg", 1e20, "[1e-07, 100000.0]"),
    ("piezo.d31_m_per_v", 1e300, "[-1e-08, 1e-08]"),
    ("piezo.length_m", 1e-300, "[1e-05, 10.0]"),
])
def test_absurd_inputs_name_the_key_and_range(key, value, span):
    with pytest.raises(ConfigError) as error:
        load_config(BOUNCE, {key: value})
    assert str(error.value) == f"{key} must be in {span}, got {float(value)!r}"


def test_periodic_power_without_backward_coupling_is_warned(tmp_path, capsys):
    path = tmp_path / "orbit.json"
    assert main(["periodic", str(BOUNCE), "--frequency", "7.96", "--json", str(path), "-q",
                 "--set", "piezo.backward_coupling=false"]) == 0
    assert f"piezofmu: warning: {guards.BACKWARD_COUPLING_WARNING}" in capsys.readouterr().err
    assert json.loads(path.read_text())["warnings"] == [guards.BACKWARD_COUPLING_WARNING]
