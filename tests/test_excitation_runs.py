"""Runs with the base motion from BaseExcitation: the orchestrator (record against sine,
ledger, reproducible random), the config and CLI errors, and the SSP in libcosim."""
import math
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from piezofmu.cli import main
from piezofmu.physics.excitation import ChirpMotion, RecordMotion, load_record
from piezofmu.run.config import ConfigError, load_config
from piezofmu.run.simulation import simulate

ROOT = Path(__file__).resolve().parents[1]
BOUNCE = ROOT / "examples" / "model1_bounce.toml"
A, F = 0.002, 7.96          # the sine of model1_bounce.toml
W = 2 * math.pi * F
SINE_KEYS = {"excitation.amplitude_m": None, "excitation.frequency_hz": None}


def _record(path, dt, duration):
    t = np.arange(0.0, duration + dt / 2, dt)
    np.savetxt(path, np.c_[t, -A * W * W * np.sin(W * t)], delimiter=",",
               header="# synthetic: the sine of model1_bounce.toml, sampled\ntime,acceleration",
               comments="")
    return path


def _kind(kind, **keys):
    return {**SINE_KEYS, "excitation.kind": kind,
            **{f"excitation.{k}": v for k, v in keys.items()}}


def test_record_of_the_sine_agrees_with_the_sine(fmu_dir, tmp_path):
    """Same impacts; each impact time within what the record's deviation from the sine
    explains: |dt_k| <= 3 delta / u_k, delta = the largest deviation of the record's
    displacement (linear interpolation of samples 0.8 ms apart, and the drift removal),
    u_k the approach speed."""
    stop, dt = 0.5, 8e-4
    path = _record(tmp_path / "sine.csv", dt, 80 / F)
    sine = simulate(load_config(BOUNCE, {"simulation.stop_time_s": stop}), fmu_dir=fmu_dir)
    record = simulate(load_config(BOUNCE, {"simulation.stop_time_s": stop,
                                           **_kind("record", record_file=str(path))}),
                      fmu_dir=fmu_dir)
    assert sine.error is None and record.error is None
    motion = RecordMotion(*load_record(path))
    ts = np.linspace(0.0, stop, 20001)
    delta = max(abs(motion.at(t)[0] - A * math.sin(W * t)) for t in ts)
    assert 1e-8 < delta < 1e-6      # (W dt)^2 / 8 of A = 4e-7 m
    assert len(record.impacts) == len(sine.impacts) >= 4
    approach = sine.impacts["vd_before"] - sine.impacts["vp_before"]
    assert np.all(np.abs(record.impacts["t"] - sine.impacts["t"]) <= 3 * delta / approach)
    assert record.average_power_w == pytest.approx(sine.average_power_w, rel=10 * delta / A)


def test_chirp_run_closes_the_energy_ledger(fmu_dir):
    """work_base + work_contact = stored(t) - stored(0) + dissipated (+ harvested) for both
    beams, the base following the chirp through the first-order hold."""
    config = load_config(BOUNCE, {"simulation.stop_time_s": 0.4,
                                  **_kind("chirp", start_hz=4.0, stop_hz=12.0, duration_s=0.4,
                                          amplitude_m=A)})
    result = simulate(config, fmu_dir=fmu_dir)
    assert result.error is None and result.impacts.size > 0
    ledger = result.summary["energy_ledger"]
    stored0 = {}
    from piezofmu.run.wiring import build_models, fmu_parameters
    models = build_models(config)
    zb, zbd = ChirpMotion(4.0, 12.0, 0.4, amplitude=A).at(0.0)[:2]
    for key in ("driving", "piezo"):
        sub = models[key]
        sub.base.z_start, sub.base.zdot_start = zb, zbd
        p = fmu_parameters(config)[key]
        sub.set_initial(0.0, p["z_start"], p["zdot_start"], p.get("voltage_start", 0.0))
        stored0[key] = sub.stored_energy()
    harvested = result.timeseries["piezo.energy"][-1]
    for key, out in (("driving", 0.0), ("piezo", harvested)):
        inflow = ledger[f"{key}.work_base"] + ledger[f"{key}.work_contact"]
        outflow = (ledger[f"{key}.energy_stored"] - stored0[key]
                   + ledger[f"{key}.energy_dissipated"] + out)
        assert inflow == pytest.approx(outflow, rel=1e-8, abs=1e-15)
    assert ledger["driving.work_base"] > 0.0


def test_random_run_is_reproducible(fmu_dir):
    keys = _kind("random", psd_m2_per_s4_per_hz=20.0, band_hz=[5.0, 15.0], duration_s=0.3,
                 seed=3)
    config = load_config(BOUNCE, {"simulation.stop_time_s": 0.3, **keys})
    first, again = simulate(config, fmu_dir=fmu_dir), simulate(config, fmu_dir=fmu_dir)
    assert first.error is None and first.impacts.size > 0
    assert np.array_equal(first.impacts["t"], again.impacts["t"])
    other = simulate(load_config(BOUNCE, {"simulation.stop_time_s": 0.3,
                                          **{**keys, "excitation.seed": 4}}), fmu_dir=fmu_dir)
    assert not np.array_equal(first.impacts["t"][:3], other.impacts["t"][:3])


@pytest.mark.parametrize("overrides, message", [
    (_kind("chirp", start_hz=1.0, stop_hz=5.0, duration_s=1.0),
     "kind = 'chirp' needs exactly one of excitation.amplitude_m"),
    (_kind("chirp", stop_hz=5.0, duration_s=1.0, amplitude_m=1e-3),
     r"missing key excitation.start_hz \(required with kind = 'chirp'\)"),
    ({"excitation.kind": "record", "excitation.record_file": "x.csv"},
     "excitation.amplitude_m is not used with kind = 'record'"),
    (_kind("record", record_file="no_such_record.csv"),
     "excitation: record_file '.*no_such_record.csv' cannot be read"),
    (_kind("random", psd_m2_per_s4_per_hz=1.0, band_hz=[5.0, 5.0], duration_s=1.0),
     r"excitation.band_hz must be \[lo, hi\] \(Hz\) with 0 <= lo < hi"),
    (_kind("random", psd_m2_per_s4_per_hz=1.0, band_hz=[1.0, 5.0], duration_s=0.1),
     "excitation.duration_s = 0.1 s must be >= simulation.stop_time_s"),
    (_kind("random", psd_m2_per_s4_per_hz=1.0, band_hz=[1.0, 5.0], duration_s=2.0, seed=-1),
     "excitation.seed must be a whole number >= 0"),
    (_kind("chirp", start_hz=1.0, stop_hz=5.0, duration_s=1.0, amplitude_m=1e-3,
           sweep="cubic"), "excitation.sweep must be one of linear, log"),
    ({"excitation.kind": "wave"}, "excitation.kind must be one of sine, chirp, record, random"),
])
def test_config_errors_name_the_key(overrides, message):
    with pytest.raises(ConfigError, match=message):
        load_config(BOUNCE, overrides)


def test_record_must_cover_the_run(tmp_path):
    path = _record(tmp_path / "short.csv", 1e-3, 0.2)
    with pytest.raises(ConfigError, match=r"excitation.record_file covers \[0.0, 0.2"):
        load_config(BOUNCE, _kind("record", record_file=str(path)))


def test_record_file_is_relative_to_the_config(tmp_path):
    _record(tmp_path / "rec.csv", 1e-3, 3.0)
    text = BOUNCE.read_text().replace(
        "amplitude_m = 0.002          # base amplitude Q\nfrequency_hz = 7.96          # at "
        "the driving beam's resonance", 'kind = "record"\nrecord_file = "rec.csv"')
    assert 'record_file = "rec.csv"' in text
    (tmp_path / "c.toml").write_text(text)
    config = load_config(tmp_path / "c.toml")
    assert config["excitation"]["record_file"] == str((tmp_path / "rec.csv").resolve())


def test_cli_bad_excitation_exits_2_naming_the_key(tmp_path, capsys):
    code = main(["simulate", str(BOUNCE), "--out", str(tmp_path), "--set",
                 "excitation.kind=\"record\"", "--set", "excitation.amplitude_m=0.001"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert err[0].startswith("piezofmu: error: excitation.amplitude_m is not used with kind")


@pytest.mark.parametrize("command", [["periodic", "--frequency", "8"],
                                     ["bifurcation", "--from", "7", "--to", "9"]])
def test_analysis_refuses_non_periodic_forcing(tmp_path, capsys, command):
    record = _record(tmp_path / "r.csv", 1e-3, 3.0)
    text = BOUNCE.read_text().replace("amplitude_m = 0.002", f'kind = "record"\nrecord_file = '
                                      f'"{record}"\n# amplitude_m').replace(
        "frequency_hz = 7.96", "# frequency_hz")
    (tmp_path / "c.toml").write_text(text)
    args = [command[0], str(tmp_path / "c.toml"), *command[1:]]
    if command[0] == "bifurcation":
        args += ["--out", str(tmp_path / "b")]
    code = main(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert err[0] == (f"piezofmu: error: {command[0]} needs periodic forcing (excitation.kind "
                      "= 'sine'), got excitation.kind = 'record'")


def test_ssp_with_a_chirp_runs_in_libcosim(fmu_dir, tmp_path):
    """export-ssp includes BaseExcitation for kind != sine; libcosim runs it, and the beams
    follow its base motion (held over each step: O(h) behind)."""
    from piezofmu.packaging.ssp import export_ssp
    from test_ssp import libcosim_run
    chirp = {"start_hz": 4.0, "stop_hz": 12.0, "duration_s": 0.5, "amplitude_m": A}
    config = load_config(BOUNCE, _kind("chirp", **chirp))
    step, stop = 1e-5, 0.01
    path = export_ssp(config, tmp_path / "c.ssp", fmu_dir=fmu_dir, step_size=step)
    with zipfile.ZipFile(path) as archive:
        root = ET.fromstring(archive.read("SystemStructure.ssd"))
        assert "resources/BaseExcitation.fmu" in archive.namelist()
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription"}
    links = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
              c.get("endConnector")) for c in root.iterfind(".//ssd:Connection", ns)}
    for key in ("driving", "piezo", "controller"):
        assert ("excitation", "a_base", key, "a_base") in links
    assert ("driving", "z_base", "controller", "z_base") not in links
    t, samples, _ = libcosim_run(path, stop, step, series_of=[("excitation", "z_base"),
                                                             ("driving", "z_base")])
    motion = ChirpMotion(4.0, 12.0, 0.5, amplitude=A)
    want = np.array([motion.at(x)[0] for x in t])
    assert np.max(np.abs(samples[("excitation", "z_base")] - want)) < 1e-12
    # held acceleration, one step behind (Jacobi): zb error ~ a' h t^2 / 2 + a h t
    a_max, rate_max = A * (2 * math.pi * 12) ** 2, A * (2 * math.pi * 12) ** 3
    bound = 2 * (a_max * step * stop + rate_max * step * stop**2)
    assert np.max(np.abs(samples[("driving", "z_base")] - want)) < bound


def _example(name):
    import importlib.util
    spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_coupling_example_first_order_hold_beats_holding(fmu_dir):
    """examples/couple_base_motion.py: the beam's integrated base follows the source FMU;
    passing the output derivative on (first-order hold) is much closer than holding a_base
    (the hold's error is O(h) in the acceleration, the first-order hold's O(h^2))."""
    example = _example("couple_base_motion")
    first = example.with_fmpy(fmu_dir, 0.3, 1e-3, first_order=True)
    held = example.with_fmpy(fmu_dir, 0.3, 1e-3, first_order=False)
    assert first < 0.05 * held
    assert first < 1e-3 * example.SOURCE["amplitude"]
    assert example.with_libcosim(fmu_dir, 0.02, 1e-4) < 1e-6


def _chirp_config(tmp_path, duration_s: float):
    """model1_bounce.toml with a 6-9 Hz chirp of ``duration_s`` (s), as tmp_path/c.toml."""
    text = BOUNCE.read_text().replace(
        "amplitude_m = 0.002          # base amplitude Q\nfrequency_hz = 7.96          # at "
        "the driving beam's resonance",
        f'kind = "chirp"\nstart_hz = 6.0\nstop_hz = 9.0\nduration_s = {duration_s}\n'
        'amplitude_m = 0.002')
    (tmp_path / "c.toml").write_text(text)
    return tmp_path / "c.toml"


def test_demo_with_a_chirp(fmu_dir, tmp_path):
    """demo --config with kind = chirp: the three cases under the same motion."""
    from piezofmu.studies import demo
    _chirp_config(tmp_path, 0.3)
    lines = []
    table = demo.run(tmp_path / "out", tmp_path / "c.toml", {"simulation.stop_time_s": 0.3},
                     progress=False, echo=lines.append)
    assert [row["case"] for row in table] == ["controlled impact", "impact, no controller",
                                              "directly excited bimorph"]
    assert all(row["average_power_w"] > 0.0 for row in table)
    assert table[1]["average_power_w"] > table[2]["average_power_w"]
    assert lines[0].endswith("and without it (bounce)")     # the config is a bounce one
    assert lines[1].startswith("base motion: excitation.kind = 'chirp'")


def test_sweep_over_a_chirp_key(fmu_dir, tmp_path):
    from piezofmu.studies.sweep import run_sweep
    _chirp_config(tmp_path, 0.2)
    rows = run_sweep(tmp_path / "c.toml", [("excitation.stop_hz", [8.0, 10.0])],
                     tmp_path / "sweep.csv", overrides={"simulation.stop_time_s": 0.2},
                     workers=1, progress=False, fmu_dir=fmu_dir)
    assert [r["excitation.stop_hz"] for r in rows] == [8.0, 10.0]
    assert all(r["error"] is None and r["average_power_w"] > 0.0 for r in rows)
    assert rows[0]["average_power_w"] != rows[1]["average_power_w"]


def test_cli_switches_the_kind_with_empty_sets(tmp_path, capsys):
    """--set key= removes a key: a sine config runs as a random one from the command line;
    a missing record file is exit 2 naming excitation.record_file."""
    code = main(["export-ssp", str(BOUNCE), "--out", str(tmp_path / "r.ssp"), "-q",
                 "--set", 'excitation.kind="random"', "--set", "excitation.amplitude_m=",
                 "--set", "excitation.frequency_hz=", "--set",
                 "excitation.psd_m2_per_s4_per_hz=1.0", "--set", "excitation.band_hz=[2, 20]",
                 "--set", "excitation.duration_s=2.0"])
    assert code == 0 and (tmp_path / "r.ssp").exists()
    code = main(["simulate", str(BOUNCE), "--out", str(tmp_path / "o"), "--set",
                 'excitation.kind="record"', "--set", "excitation.amplitude_m=", "--set",
                 "excitation.frequency_hz=", "--set", 'excitation.record_file="nope.csv"'])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert err[0].startswith("piezofmu: error: excitation: record_file ")
    assert "nope.csv' cannot be read: No such file or directory" in err[0]


@pytest.mark.parametrize("kind", ["sine", "chirp"])
def test_a_validated_config_validates_again(kind):
    from piezofmu.run.config import validate
    overrides = {} if kind == "sine" else _kind("chirp", start_hz=2.0, stop_hz=9.0,
                                                duration_s=1.0, amplitude_m=A)
    config = load_config(BOUNCE, overrides)
    assert validate(config) == config


def test_direct_bimorph_through_base_excitation_matches_the_internal_sine(fmu_dir):
    """studies.direct.run_with_excitation with kind = sine against the FMU's internal sine
    (fmpy.simulate_fmu): the same average power up to the first-order hold's error,
    (omega h)^2 / 2 = 0.2 % of the acceleration at 10 Hz and h = 1 ms."""
    from piezofmu.studies import direct
    f, q, r = 10.0, 2e-3, 33e3
    internal = direct.run(fmu_dir / "PiezoBimorph.fmu", f, q, r, periods=40)
    external = direct.run_with_excitation(
        fmu_dir, {"kind": "sine", "amplitude": q, "frequency": f},
        {"parameters_from": "geometry", "resistance": r}, 40 / f, 1e-3, settle=30 / f)
    assert external["average_power_w"] == pytest.approx(internal["average_power_w"], rel=1e-2)


def test_direct_bimorph_steps_end_at_every_sample_of_a_record(fmu_dir, tmp_path,
                                                             monkeypatch):
    """studies.direct steps behind BaseExcitation by the master's rule
    (cosim.master.to_breakpoint): with samples 0.7 ms apart and max_step 1 ms, every step
    ends at the next sample (0.7 ms, never 1 ms), the step ends are the sample times, and
    the lengths, which differ in their last bits (t accumulates), are snapped to one (the
    FMUs keep one propagator per length)."""
    from piezofmu.cosim.instance import FmuInstance
    from piezofmu.run.wiring import fmu_parameters
    from piezofmu.studies import direct
    lengths, step = set(), FmuInstance.step

    def recorded(self, h, *args, **kwargs):
        lengths.add(h)
        return step(self, h, *args, **kwargs)
    monkeypatch.setattr(FmuInstance, "step", recorded)
    dt, stop = 7e-4, 0.07
    path = _record(tmp_path / "rec.csv", dt, 0.2)
    config = load_config(BOUNCE, {"simulation.stop_time_s": stop,
                                  **_kind("record", record_file=str(path))})
    r = direct.run_with_excitation(fmu_dir, fmu_parameters(config)["excitation"],
                                   {"parameters_from": "geometry"}, stop, 1e-3)
    times = r["series"]["time"]
    assert len(times) == round(stop / dt) + 1
    assert np.max(np.abs(times - dt * np.arange(len(times)))) < 1e-12
    assert len(lengths) == 1 and abs(lengths.pop() - dt) < 1e-15
