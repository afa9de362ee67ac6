"""The Python API as the README shows it: top-level names, Result as numpy arrays."""
import csv
import math
from pathlib import Path

import numpy as np
import pytest

import piezofmu

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SHORT = {"simulation.stop_time_s": 0.6}


def test_top_level_names_are_the_functions_not_modules():
    for name in ("simulate", "load_config", "build_fmus", "periodic_orbit", "continue_orbit",
                 "bifurcation_diagram"):
        assert callable(getattr(piezofmu, name)), name
    assert isinstance(piezofmu.Result, type)


@pytest.fixture(scope="module")
def run(fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("api")
    config = piezofmu.load_config(EXAMPLES / "model1_bounce.toml", SHORT)
    return piezofmu.simulate(config, out_dir=out, fmu_dir=fmu_dir, progress=False), out


def test_result_arrays_are_the_written_files(run):
    result, out = run
    with open(out / "timeseries.csv", newline="") as handle:
        table = list(csv.DictReader(handle))
    assert isinstance(result.time, np.ndarray) and len(result.time) == len(table)
    for column in ("time", "piezo.voltage", "driving.z", "piezo.energy"):
        written = np.array([float(row[column]) for row in table])
        assert np.array_equal(result.timeseries[column], written), column
    with open(out / "impacts.csv", newline="") as handle:
        impacts = list(csv.DictReader(handle))
    assert result.impacts.dtype.names == ("t", "z", "vd_before", "vp_before", "vd_after",
                                          "vp_after", "impulse")
    assert len(result.impacts) == len(impacts) == result.summary["impacts"] > 0
    assert np.array_equal(result.impacts["t"], [float(i["t"]) for i in impacts])
    assert set(result.phases["phase"]) <= {"stick", "chattering", "free_vibration",
                                          "rapid_impact"}


def test_summary_reads_as_attributes_and_power_is_energy_over_time(run):
    result, _ = run
    assert result.average_power_w == result.summary["average_power_w"]
    energy = result.timeseries["piezo.energy"]
    assert result.energy_j == pytest.approx(energy[-1] - energy[0], rel=1e-15)
    assert result.average_power_w == pytest.approx(
        result.energy_j / (result.time[-1] - result.time[0]), rel=1e-15)
    # the power after a transient is the energy difference over that window
    t0 = 0.3
    keep = result.time >= t0
    expected = (energy[keep][-1] - energy[keep][0]) / (result.time[keep][-1] - result.time[keep][0])
    assert result.average_power_after(t0) == pytest.approx(expected, rel=1e-15)
    assert result.peak_voltage_after(t0) == np.max(np.abs(result.timeseries["piezo.voltage"][keep]))
    with pytest.raises(AttributeError, match="no attribute or summary key"):
        result.no_such_key  # noqa: B018


def test_plot_writes_the_standard_figures(run, tmp_path):
    result, _ = run
    paths = result.plot(tmp_path)
    stems = {p.stem for p in paths}
    assert stems == {"tip_displacements", "voltage_power", "phase_portrait", "impact_map"}
    assert all(p.stat().st_size > 1000 for p in paths)


def test_simulate_takes_a_path_as_the_readme_shows(fmu_dir, tmp_path):
    path = tmp_path / "short.toml"
    path.write_text((EXAMPLES / "model1_bounce.toml").read_text()
                    .replace("stop_time_s = 2.0", "stop_time_s = 0.2"))
    assert "stop_time_s = 0.2" in path.read_text()
    result = piezofmu.simulate(path, fmu_dir=fmu_dir, progress=False)
    assert math.isclose(result.time[-1], 0.2, abs_tol=1e-12)


def test_readme_python_snippet_runs_as_written(fmu_dir, tmp_path, monkeypatch):
    """The README's Python block, run as written from a folder that has examples/."""
    readme = (EXAMPLES.parent / "README.md").read_text()
    block = readme.split("```python\n", 1)[1].split("```", 1)[0]
    (tmp_path / "examples").symlink_to(EXAMPLES)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("PIEZOFMU_FMU_DIR", str(fmu_dir))
    namespace = {}
    exec(compile(block, "README.md", "exec"), namespace)
    result, orbit = namespace["result"], namespace["orbit"]
    assert (tmp_path / "out" / "model1" / "figures" / "impact_map.png").is_file()
    assert len(result.impacts) == result.summary["impacts"] > 0
    # the P-1 orbit at 7.96 Hz has one impact per period, and the run settles on it: the
    # orbit's average power is the run's over its last second to within a few percent
    assert (orbit.n, orbit.m) == (1, 1)
    assert orbit.power == pytest.approx(result.average_power_after(1.0), rel=0.05)


def test_open_result_of_a_csv_run_says_what_it_reads(tmp_path):
    """A folder without results.h5 (a CSV run's) gives a FileNotFoundError naming the file
    and the output formats that write it, not h5py's "unable to open" message."""
    with pytest.raises(FileNotFoundError, match=r"results\.h5: no such file .*"
                       r"output\.format = \"hdf5\" or \"both\""):
        piezofmu.open_result(tmp_path)
