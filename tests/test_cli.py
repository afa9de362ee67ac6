"""Every CLI command on the examples (short stop times): exit codes and the files it writes."""
import json
import zipfile
from pathlib import Path

import pytest

from piezofmu.cli import main

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SHORT = ["--set", "simulation.stop_time_s=0.3"]


@pytest.fixture(autouse=True)
def built_fmus(fmu_dir, monkeypatch):
    """The commands use the session's FMUs instead of building into the user cache."""
    monkeypatch.setenv("PIEZOFMU_FMU_DIR", str(fmu_dir))


def test_build_writes_the_fmus(tmp_path):
    assert main(["build", "--out", str(tmp_path), "-q"]) == 0
    assert sorted(p.name for p in tmp_path.glob("*.fmu")) == [
        "BaseExcitation.fmu", "ContactForce.fmu", "DrivingBeam.fmu", "ImpactController.fmu",
        "PiezoBimorph.fmu"]


@pytest.mark.parametrize("example", ["model1_bounce", "model2_light_bimorph", "model3_pluck"])
def test_simulate_writes_results(tmp_path, example, capsys):
    out = tmp_path / example
    assert main(["simulate", str(EXAMPLES / f"{example}.toml"), "--out", str(out), *SHORT]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["simulated_time_s"] == pytest.approx(0.3)
    assert summary["impacts"] > 0 and summary["average_power_w"] > 0
    for name in ("timeseries.csv", "impacts.csv", "phases.csv"):
        lines = (out / name).read_text().splitlines()
        assert len(lines) > 1
    assert (out / "impacts.csv").read_text().count("\n") == summary["impacts"] + 1
    assert json.loads(capsys.readouterr().out.split("results in")[0])["impacts"] == \
        summary["impacts"]


def test_bad_input_exits_2_with_one_line(tmp_path, capsys):
    code = main(["simulate", str(EXAMPLES / "model1_bounce.toml"), "--out", str(tmp_path),
                 "--set", "contact.restitution=1.5"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "contact.restitution" in err[0]
    assert main(["simulate", str(tmp_path / "missing.toml"), "--out", str(tmp_path)]) == 2
    assert main(["simulate", str(EXAMPLES / "model1_bounce.toml"), "--out", str(tmp_path),
                 "--set", "nonsense"]) == 2


def test_quiet_prints_nothing(tmp_path, capsys):
    assert main(["simulate", str(EXAMPLES / "model1_bounce.toml"), "--out", str(tmp_path),
                 "-q", *SHORT]) == 0
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == ""


def test_demo_prints_table_and_writes_plots(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), *SHORT]) == 0
    out = capsys.readouterr().out
    for case in ("controlled impact", "impact, no controller", "directly excited bimorph"):
        assert case in out
    figures = tmp_path / "figures"
    for name in ("tip_displacements", "voltage_power", "phase_portrait", "impact_map",
                 "power_vs_frequency"):
        for ext in ("png", "svg"):
            assert (figures / f"{name}.{ext}").stat().st_size > 1000
    assert (tmp_path / "controlled" / "summary.json").exists()


def test_direct_prints_voltage_and_power(capsys):
    assert main(["direct", "--frequency", "20", "--amplitude", "0.001"]) == 0
    out = capsys.readouterr().out
    assert "voltage amplitude" in out and "average power" in out


def test_export_ssp_writes_an_archive(tmp_path):
    target = tmp_path / "system.ssp"
    assert main(["export-ssp", str(EXAMPLES / "model2_light_bimorph.toml"), "--out",
                 str(target), "-q"]) == 0
    names = zipfile.ZipFile(target).namelist()
    assert "SystemStructure.ssd" in names and "resources/ContactForce.fmu" in names
    assert main(["export-ssp", str(EXAMPLES / "model3_pluck.toml"), "--out",
                 str(target)]) == 2


def test_sweep_writes_csv(tmp_path):
    out = tmp_path / "sweep"
    assert main(["sweep", str(EXAMPLES / "model1_bounce.toml"), "--param",
                 "excitation.frequency_hz", "--from", "7", "--to", "8", "--points", "2",
                 "--out", str(out), "--workers", "1", "-q", *SHORT]) == 0
    lines = (out / "sweep.csv").read_text().splitlines()
    assert len(lines) == 3


def test_every_command_has_help(capsys):
    for command in ("build", "simulate", "demo", "direct", "export-ssp", "sweep"):
        with pytest.raises(SystemExit) as exit_:
            main([command, "--help"])
        assert exit_.value.code == 0
        assert "usage: piezofmu " + command in capsys.readouterr().out
