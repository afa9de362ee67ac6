"""The small frictions of the command line: -q anywhere, export-ssp's --out, the help text."""
import re
from pathlib import Path

import pytest

from piezofmu.cli import main, parser

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
SHORT = ["--set", "simulation.stop_time_s=0.2"]


@pytest.fixture(autouse=True)
def built_fmus(fmu_dir, monkeypatch):
    monkeypatch.setenv("PIEZOFMU_FMU_DIR", str(fmu_dir))


def test_quiet_demo_prints_nothing(tmp_path, capsys):
    """-q before the command name (it used to be reset by the subcommand's default)."""
    assert main(["-q", "demo", "--out", str(tmp_path), *SHORT]) == 0
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == ""
    written = {p.stem for p in (tmp_path / "figures").iterdir()}
    assert written == set(readme_table("figure")) and len(written) == 5


def readme_table(first_column: str) -> list[str]:
    """The `names` in the first column of the README table headed ``first_column``."""
    text = (ROOT / "README.md").read_text()
    table = text.split(f"| {first_column} | what |\n|---|---|\n", 1)[1].split("\n\n", 1)[0]
    return [re.match(r"\| `([^`]+)`", line).group(1) for line in table.splitlines()]


def test_readme_lists_every_fmu_the_build_writes(tmp_path):
    assert main(["build", "--out", str(tmp_path), "-q"]) == 0
    assert sorted(readme_table("FMU")) == sorted(p.name for p in tmp_path.glob("*.fmu"))


def test_export_ssp_requires_out(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as stop:
        main(["export-ssp", str(EXAMPLES / "model1_bounce.toml")])
    assert stop.value.code == 2
    assert "the following arguments are required: --out" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []          # nothing written into the current folder
    assert main(["export-ssp", str(EXAMPLES / "model1_bounce.toml"), "--out",
                 str(tmp_path / "h.ssp")]) == 0
    assert capsys.readouterr().out.startswith(f"{tmp_path / 'h.ssp'}: SSP 1.0 system")


def test_help_gives_the_readme_exit_codes():
    readme = (ROOT / "README.md").read_text()
    documented = re.search(r"Exit codes: (0 success, 2 bad input or an FMU error \(one line "
                           r"naming the cause\), 130 stopped by Ctrl-C or SIGTERM \(one line "
                           r"naming what was interrupted\), 1 a sweep with failed points or "
                           r"another failure)", readme.replace("\n", " "))
    assert documented is not None
    assert documented.group(1) in " ".join(parser().format_help().split())


FIGURES = {"tip_displacements", "voltage_power", "phase_portrait", "impact_map"}


def test_simulate_plot_writes_the_standard_figures(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", str(EXAMPLES / "model1_bounce.toml"), "--out", str(out),
                 "--plot", *SHORT]) == 0
    assert capsys.readouterr().out.strip().endswith(f"figures in {out / 'figures'}")
    assert {p.name for p in (out / "figures").iterdir()} == {
        f"{name}.{ext}" for name in FIGURES for ext in ("png", "svg")}
    assert main(["simulate", str(EXAMPLES / "model1_bounce.toml"), "--out",
                 str(tmp_path / "quiet"), "--plot", "-q", *SHORT]) == 0
    assert capsys.readouterr().out == ""
    assert (tmp_path / "quiet" / "figures" / "impact_map.svg").is_file()


def test_direct_plot_writes_its_figure(tmp_path, capsys):
    assert main(["direct", "--frequency", "120.3", "--amplitude", "1e-5", "--plot",
                 "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].startswith("directly excited bimorph at 120.3 Hz, Q = 0.01 mm")
    assert printed[1].startswith("  on its optimal load (closed form): directly excited "
                                 "bimorph at 120.3 Hz")
    assert printed[2] == f"figures in {tmp_path}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["direct_response.png",
                                                         "direct_response.svg"]
    assert main(["direct", "--frequency", "120.3", "--amplitude", "1e-5", "-q"]) == 0
    assert capsys.readouterr().out == ""


BOUNCE = str(EXAMPLES / "model1_bounce.toml")
QUIET_RUNS = {
    "build": lambda out: ["build", "--out", str(out)],
    "simulate": lambda out: ["simulate", BOUNCE, "--out", str(out), *SHORT],
    "direct": lambda out: ["direct", "--frequency", "50", "--amplitude", "1e-4"],
    "export-ssp": lambda out: ["export-ssp", BOUNCE, "--out", str(out / "h.ssp")],
    "periodic": lambda out: ["periodic", BOUNCE, "--frequency", "7.96", "--json",
                             str(out / "orbit.json")],
    "bifurcation": lambda out: ["bifurcation", BOUNCE, "--from", "7.96", "--to", "8.0",
                                "--max-points", "5", "--no-plots", "--out", str(out)],
    "sweep": lambda out: ["sweep", BOUNCE, "--param", "excitation.frequency_hz", "--from",
                          "7", "--to", "8", "--points", "2", "--workers", "1",
                          "--out", str(out), *SHORT],
}


@pytest.mark.parametrize("command", sorted(QUIET_RUNS))
def test_every_command_is_silent_with_q(tmp_path, capsys, command):
    """README: every command takes -q (only errors); here after its name (the demo test
    puts it before)."""
    assert main([*QUIET_RUNS[command](tmp_path), "-q"]) == 0
    captured = capsys.readouterr()
    assert (captured.out, captured.err) == ("", "")
    assert any(tmp_path.iterdir()) or command == "direct"
