"""Issue 11, points 5-8: outputs that tell the truth.

5. summary.json says "complete": false from the start until the run has ended; SIGINT and
   SIGTERM end a run with one line, what was simulated written, exit 130;
6. a run owns its folder: a held folder is refused, an older run's files are removed;
7. runaway sizes are refused before the run, naming the keys; --max-output-gb raises it;
8. the FMU cache survives concurrent first runs and killed builds; no extracted FMU folder
   is left behind.
"""
import csv
import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from piezofmu.cli import main
from piezofmu.packaging.build import FMUS
from piezofmu.packaging.cache import (EXTRACTED, ensure_fmus, fmu_is_usable,
                                      persistent_extraction)
from piezofmu.run import guards, outputs
from piezofmu.run.config import ConfigError, load_config

ROOT = Path(__file__).resolve().parent.parent
BOUNCE = ROOT / "examples" / "model1_bounce.toml"


pytestmark = pytest.mark.usefixtures("use_session_fmus")


def _cli(*args, env=None, **kwargs):
    return subprocess.Popen([sys.executable, "-m", "piezofmu.cli", *map(str, args)],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kwargs)


def _wait_for(predicate, process, seconds=60.0):
    deadline = time.monotonic() + seconds
    while not predicate():
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def _summary(folder: Path):
    try:
        return json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return None


def _rows(folder: Path) -> list[dict]:
    with open(folder / "timeseries.csv", newline="") as handle:
        return list(csv.DictReader(handle))


# --- 5. partial runs -----------------------------------------------------------------------

@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_stopped_run_says_so_and_keeps_what_it_did(tmp_path, signum):
    out = tmp_path / "run"
    process = _cli("simulate", BOUNCE, "--out", out, "-q", "--set",
                   "simulation.stop_time_s=200")
    try:
        _wait_for(lambda: sum(p.stat().st_size for p in (out / "spool").glob("*")) > 20000,
                  process)      # rows stream to the spool (i15), the CSV comes at the end
        running = _summary(out)
        assert running["complete"] is False       # written at the start
        process.send_signal(signum)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("piezofmu: interrupted at t = ")
    stopped_at = float(lines[0].split("t = ")[1].split(" s")[0])
    summary = _summary(out)
    assert summary["complete"] is False and summary["interrupted"] is True
    assert summary["error"] == f"interrupted at t = {stopped_at:.6g} s"
    assert 0.0 < summary["simulated_time_s"] < 200.0
    assert summary["simulated_time_s"] == pytest.approx(stopped_at, rel=1e-5)
    assert float(_rows(out)[-1]["time"]) == pytest.approx(summary["simulated_time_s"])


def test_a_finished_run_is_complete(tmp_path):
    assert main(["simulate", str(BOUNCE), "--out", str(tmp_path), "-q", "--set",
                 "simulation.stop_time_s=0.1"]) == 0
    summary = _summary(tmp_path)
    assert summary["complete"] is True and summary["interrupted"] is False
    assert summary["error"] is None and summary["warnings"] == []


# --- 6. one run per folder -----------------------------------------------------------------

def test_an_older_runs_files_are_removed(tmp_path):
    (tmp_path / "summary.json").write_text(json.dumps(
        {"complete": True, "average_power_w": 123.0,
         "files": ["timeseries.csv", "extra_from_old_run.csv", "../outside.txt"]}))
    (tmp_path / "extra_from_old_run.csv").write_text("old\n")
    (tmp_path / "phases.csv").write_text("old\n")
    (tmp_path / "notes.txt").write_text("the user's own file\n")
    (tmp_path.parent / "outside.txt").write_text("not in the folder\n")
    assert main(["simulate", str(BOUNCE), "--out", str(tmp_path), "-q", "--set",
                 "simulation.stop_time_s=0.1"]) == 0
    assert not (tmp_path / "extra_from_old_run.csv").exists()
    assert (tmp_path / "phases.csv").read_text() != "old\n"
    assert (tmp_path / "notes.txt").exists() and (tmp_path.parent / "outside.txt").exists()
    summary = _summary(tmp_path)
    assert summary["average_power_w"] != 123.0 and summary["complete"] is True


def test_an_older_runs_files_go_even_if_the_new_run_writes_fewer(tmp_path):
    """A rerun that fails at load leaves the folder alone; one that starts owns it."""
    (tmp_path / "impacts.csv").write_text("old\n")
    with outputs.RunFolder(tmp_path) as folder:
        assert (tmp_path / "impacts.csv").exists()      # locked, not yet started
        folder.remove_older_run()
        folder.start()
        assert not (tmp_path / "impacts.csv").exists()
        assert _summary(tmp_path) == {"complete": False}


def test_a_run_writes_only_files_the_next_run_removes(tmp_path):
    """outputs.OUTPUT_FILES is every file a run exports (CSV and HDF5): a file added to the
    export but not to the list would survive the next run; removing the older run's files
    (even with a summary that lists none) leaves only the lock and the spool."""
    from piezofmu.run import export
    assert main(["simulate", str(BOUNCE), "--out", str(tmp_path), "-q", "--set",
                 "simulation.stop_time_s=0.05", "--set", "output.format=\"both\""]) == 0
    kept = {outputs.LOCK_NAME, "spool"}
    written = {p.name for p in tmp_path.iterdir()} - kept
    assert written == set(outputs.OUTPUT_FILES)
    assert export.RESULTS_H5 in written and {f"{t}.csv" for t in export.TABLES} <= written
    assert _summary(tmp_path)["files"] == list(outputs.OUTPUT_FILES)
    (tmp_path / "summary.json").write_text(json.dumps({"complete": True}))
    with outputs.RunFolder(tmp_path) as folder:
        folder.remove_older_run()
    assert {p.name for p in tmp_path.iterdir()} <= kept


def test_a_folder_held_by_a_running_process_is_refused(tmp_path, capsys):
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\nfrom piezofmu.run.outputs import RunFolder\n"
         f"with RunFolder({str(tmp_path)!r}) as f:\n    f.start()\n"
         "    print('held', flush=True)\n"
         "    time.sleep(60)\n"], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        code = main(["simulate", str(BOUNCE), "--out", str(tmp_path), "-q", "--set",
                     "simulation.stop_time_s=0.1"])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1
        assert err[0] == (f"piezofmu: error: --out {tmp_path} is in use by a running piezofmu "
                          f"process (pid {holder.pid}): wait for it, or choose another folder")
        assert _summary(tmp_path) == {"complete": False}      # the holder's, untouched
    finally:
        holder.kill()
        holder.wait()
    # the holder died: its lock went with it
    assert main(["simulate", str(BOUNCE), "--out", str(tmp_path), "-q", "--set",
                 "simulation.stop_time_s=0.1"]) == 0


# --- 7. sizes ------------------------------------------------------------------------------

def test_runaway_sizes_are_refused_naming_the_keys(tmp_path, capsys):
    started = time.monotonic()
    code = main(["simulate", str(BOUNCE), "--out", str(tmp_path / "big"), "--set",
                 "simulation.stop_time_s=1e6"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and time.monotonic() - started < 5.0
    rows = 1e6 / 5e-4 + 1
    assert err[0] == (f"piezofmu: error: simulation.stop_time_s / simulation.output_interval_s "
                      f"give {rows:.4g} rows (about {rows * 288 / 1e9:.3g} GB), above the "
                      f"limit of 1 GB: raise simulation.output_interval_s, shorten the run, "
                      f"or raise --max-output-gb")
    assert not (tmp_path / "big").exists()
    assert main(["simulate", str(BOUNCE), "--out", str(tmp_path), "--set",
                 "simulation.output_interval_s=1e-12"]) == 2
    assert "simulation.output_interval_s must be in" in capsys.readouterr().err


def test_the_size_limit_is_the_users(tmp_path):
    config = load_config(BOUNCE, {"simulation.stop_time_s": 1e4})     # 2e7 rows, 5.8 GB
    with pytest.raises(ConfigError, match="above the limit of 1 GB"):
        guards.check_output_size(config)
    guards.check_output_size(config, max_output_gb=10.0)
    with pytest.raises(ConfigError, match="above the limit of 0.001 GB"):
        guards.check_output_size(load_config(BOUNCE), max_output_gb=1e-3)


def test_a_runaway_sweep_is_refused(tmp_path, capsys):
    started = time.monotonic()
    code = main(["sweep", str(BOUNCE), "--param", "excitation.frequency_hz", "--from", "5",
                 "--to", "10", "--points", "100000000", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and time.monotonic() - started < 5.0
    assert err[0].startswith("piezofmu: error: --points: 1e+08 sweep points")
    assert "raise --max-output-gb" in err[0]


# --- 8. the FMU cache ----------------------------------------------------------------------

def _fresh_env(tmp_path):
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path / "cache"), TMPDIR=str(tmp_path / "tmp"))
    env.pop("PIEZOFMU_FMU_DIR", None)
    (tmp_path / "tmp").mkdir()
    return env


def test_concurrent_first_runs_on_an_empty_cache(tmp_path):
    env = _fresh_env(tmp_path)
    runs = [_cli("simulate", BOUNCE, "--out", tmp_path / f"run{i}", "-q", "--set",
                 "simulation.stop_time_s=0.05", env=env) for i in range(3)]
    outcomes = [(run.wait(timeout=300), run.communicate()[1]) for run in runs]
    assert [code for code, _ in outcomes] == [0, 0, 0], outcomes
    [folder] = (tmp_path / "cache" / "piezofmu" / "fmus").iterdir()
    assert all(fmu_is_usable(folder / f"{name}.fmu") for name in FMUS)
    assert not list(folder.glob("*.part"))
    # no temporary extraction: one persistent folder per FMU the runs used, none unfinished
    assert sorted(p.name for p in (tmp_path / "tmp").iterdir()) == []
    assert sorted(p.name for p in (folder / EXTRACTED).iterdir()) == sorted(
        persistent_extraction(folder / f"{name}.fmu").name
        for name in ("DrivingBeam", "PiezoBimorph"))


def test_a_broken_cached_fmu_is_rebuilt(tmp_path):
    good = ensure_fmus(tmp_path)
    path = good / "PiezoBimorph.fmu"
    whole = path.read_bytes()
    path.write_bytes(whole[: len(whole) // 2])            # a build killed mid-write
    assert not fmu_is_usable(path)
    assert ensure_fmus(tmp_path) == good
    assert fmu_is_usable(path) and path.read_bytes() == whole   # deterministic rebuild
    # a zip with a corrupt member (CRC) is broken too
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo("modelDescription.xml")
    data = bytearray(whole)
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)
    data[start + 10] ^= 0xFF
    path.write_bytes(bytes(data))
    assert not fmu_is_usable(path)
    ensure_fmus(tmp_path)
    assert path.read_bytes() == whole


def test_extracted_fmus_are_removed_on_errors_and_after_kills(tmp_path, own_fmu_dir):
    """An FMU of the user's own folder: extracted per process (see test_fmu_extraction)."""
    env = _fresh_env(tmp_path)
    stale = tmp_path / "tmp" / "piezofmu-fmu-999999999-abc"     # a killed process's (no pid)
    stale.mkdir()
    failing = ("from piezofmu.cosim.instance import FmuInstance\n"
               f"FmuInstance({str(own_fmu_dir / 'PiezoBimorph.fmu')!r}, 'p', "
               "{'resistance': -1.0})\n")
    run = subprocess.run([sys.executable, "-c", failing], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 1 and "FmuError" in run.stderr and "resistance" in run.stderr
    assert sorted(p.name for p in (tmp_path / "tmp").iterdir()) == []


@pytest.mark.parametrize("record, kind", [("full", "csv"), ("statistics", "csv"),
                                          ("statistics", "hdf5")])
def test_the_summary_lists_the_files_the_run_wrote_and_no_other(tmp_path, record, kind):
    """summary.json "files" and units.json name what is there: a CSV run has no results.h5,
    a statistics-only run no timeseries.csv."""
    assert main(["simulate", str(BOUNCE), "--out", str(tmp_path), "-q", "--set",
                 "simulation.stop_time_s=0.05", "--set", f"output.record=\"{record}\"",
                 "--set", f"output.format=\"{kind}\""]) == 0
    written = {p.name for p in tmp_path.iterdir()} - {outputs.LOCK_NAME, "spool"}
    assert set(_summary(tmp_path)["files"]) == written
    assert ("timeseries.csv" in written) == (record == "full" and kind == "csv")
    if kind == "csv":
        listed = json.loads((tmp_path / "units.json").read_text())
        assert set(listed) == {name for name in written if name.endswith(".csv")}
