"""Long runs: a run killed with SIGKILL and resumed equals the uninterrupted run; a checkpoint
of another config or FMU build is refused; results.h5 round-trips data and metadata; the
statistics-only record closes against the full one."""
import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import h5py
import numpy as np
import pytest

import piezofmu
from piezofmu.cli import main
from piezofmu.run.config import load_config
from piezofmu.run.result import open_result
from piezofmu.run.simulation import simulate

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
BOUNCE = EXAMPLES / "model1_bounce.toml"
# 5000 rows per simulated second: the spool's 4096-row buffer reaches the disk between two
# checkpoints, so the killed run leaves rows past its last checkpoint that resuming drops
KILLED = {"simulation.stop_time_s": 4.0, "simulation.output_interval_s": 2e-4,
          "output.checkpoint_interval_s": 1.0, "output.checkpoint_wall_s": 0.0,
          "output.format": "both"}


def _sets(overrides):
    args = []
    for key, value in overrides.items():
        args += ["--set", f"{key}={json.dumps(value)}"]
    return args


def _spool_state(out):
    """(checkpoint or None, records of timeseries.bin on disk)."""
    spool = out / "spool"
    try:
        saved = json.loads((spool / "checkpoint.json").read_text())
        meta = json.loads((spool / "meta.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None, 0
    itemsize = np.dtype([tuple(f) for f in meta["tables"]["timeseries"]]).itemsize
    return saved, (spool / "timeseries.bin").stat().st_size // itemsize


def _assert_same_run(resumed, reference):
    for name in reference.timeseries:
        assert np.array_equal(resumed.timeseries[name], reference.timeseries[name]), name
    for table in ("impacts", "phases", "windows"):
        assert np.array_equal(getattr(resumed, table), getattr(reference, table)), table
    assert resumed.summary["energy_j"] == pytest.approx(reference.summary["energy_j"],
                                                        rel=1e-12, abs=0.0)
    for key in ("average_power_w", "impacts", "simulated_time_s", "phases", "energy_ledger"):
        assert resumed.summary[key] == reference.summary[key], key


def _kill_when(config, overrides, out, fmu_dir, ready):
    """Start ``piezofmu simulate``, SIGKILL it once ``ready(checkpoint, records on disk)``;
    the checkpoint it was killed after, and the command."""
    command = [sys.executable, "-m", "piezofmu.cli", "simulate", str(config), "--out",
               str(out), "-q", *_sets(overrides)]
    env = dict(os.environ, PIEZOFMU_FMU_DIR=str(fmu_dir))
    run = subprocess.Popen(command, env=env, stderr=subprocess.PIPE)
    deadline, killed_after = time.monotonic() + 120, None
    while run.poll() is None and time.monotonic() < deadline:
        saved, on_disk = _spool_state(out)
        if saved and not saved["complete"] and ready(saved, on_disk):
            run.send_signal(signal.SIGKILL)
            killed_after = dict(saved, on_disk=on_disk)
            break
        time.sleep(0.005)
    run.wait()
    assert killed_after is not None, "the run ended before it could be killed mid-way"
    assert run.returncode == -signal.SIGKILL
    # a killed run's folder says so (issue 11): the summary written at the start stays
    assert json.loads((out / "summary.json").read_text())["complete"] is False
    resumed = subprocess.run(command + ["--resume"], env=env, capture_output=True, text=True,
                             timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    return killed_after


def _assert_same_files(out, reference_dir):
    for name in ("timeseries.csv", "impacts.csv", "phases.csv", "windows.csv"):
        assert (out / name).read_bytes() == (reference_dir / name).read_bytes(), name


def test_sigkill_mid_run_then_resume_equals_the_uninterrupted_run(fmu_dir, tmp_path):
    out = tmp_path / "killed"
    saved = _kill_when(BOUNCE, KILLED, out, fmu_dir,
                       lambda saved, on_disk: on_disk > saved["store"]["counts"]["timeseries"])
    assert 1.0 <= saved["time"] < 4.0
    assert saved["on_disk"] > saved["store"]["counts"]["timeseries"]   # rows to drop
    reference_dir = tmp_path / "uninterrupted"
    reference = simulate(load_config(BOUNCE, KILLED), reference_dir, fmu_dir, progress=False)
    assert reference.summary["impacts"] > 20
    _assert_same_run(open_result(out), reference)
    _assert_same_files(out, reference_dir)


def test_resume_from_a_checkpoint_taken_while_the_tips_stick(fmu_dir, tmp_path):
    """Model II at 3 Hz without the controller sticks from t = 0.069 s to 0.137 s: the
    checkpoint at 0.1 s holds a stuck master (held force, release search) and resumes."""
    config = EXAMPLES / "model2_low_frequency.toml"
    overrides = {"contact.mode": "bounce", "simulation.stop_time_s": 0.6,
                 "output.checkpoint_interval_s": 0.1, "output.checkpoint_wall_s": 0.0}
    out = tmp_path / "killed"
    saved = _kill_when(config, overrides, out, fmu_dir, lambda saved, _: saved["time"] > 0.05)
    assert saved["time"] == pytest.approx(0.1) and saved["master"]["stuck"]
    reference_dir = tmp_path / "uninterrupted"
    reference = simulate(load_config(config, overrides), reference_dir, fmu_dir,
                         progress=False)
    assert reference.summary["statistics"]["events"]["stick"] >= 2
    _assert_same_run(simulate(load_config(config, overrides), out, fmu_dir, progress=False,
                              resume=True), reference)
    _assert_same_files(out, reference_dir)


@pytest.fixture
def finished_run(fmu_dir, tmp_path):
    out = tmp_path / "run"
    overrides = {"simulation.stop_time_s": 0.2, "output.checkpoint_interval_s": 0.05}
    assert main(["simulate", str(BOUNCE), "--out", str(out), "-q", "--fmu-dir",
                 str(fmu_dir), *_sets(overrides)]) == 0
    return out, overrides


def _refused_resume(out, fmu_dir, overrides, capsys) -> str:
    """``piezofmu simulate --resume`` of ``out``: it exits 2 with one line, returned."""
    capsys.readouterr()
    code = main(["simulate", str(BOUNCE), "--out", str(out), "-q", "--resume", "--fmu-dir",
                 str(fmu_dir), *_sets(overrides)])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1
    return lines[0]


def test_resume_refuses_a_checkpoint_of_another_config(finished_run, fmu_dir, capsys):
    out, overrides = finished_run
    line = _refused_resume(out, fmu_dir, dict(overrides, **{"contact.restitution": 0.5}),
                           capsys)
    assert line.startswith("piezofmu: error: checkpoint ") and "another config" in line


def test_resume_refuses_a_checkpoint_of_another_fmu_build(finished_run, fmu_dir, tmp_path,
                                                          capsys):
    out, overrides = finished_run
    other = tmp_path / "other_fmus"
    shutil.copytree(fmu_dir, other)
    with zipfile.ZipFile(other / "PiezoBimorph.fmu", "a") as fmu:   # another build
        fmu.writestr("documentation/rebuilt.txt", "rebuilt")
    line = _refused_resume(out, other, overrides, capsys)
    assert "another build of PiezoBimorph.fmu" in line


def test_resume_refuses_a_checkpoint_of_an_older_format(finished_run, fmu_dir, capsys):
    """A checkpoint of format 1 (its master state has no ``_past``: the master of that
    version) is refused in one line, not resumed into a KeyError."""
    out, overrides = finished_run
    path = out / "spool" / "checkpoint.json"
    saved = json.loads(path.read_text())
    del saved["master"]["_past"]
    path.write_text(json.dumps(dict(saved, complete=False, format="piezofmu checkpoint 1")))
    line = _refused_resume(out, fmu_dir, overrides, capsys)
    assert "written by another version of piezofmu (format 'piezofmu checkpoint 1'" in line


def test_resume_refuses_a_spool_shorter_than_its_checkpoint(finished_run, fmu_dir, capsys):
    out, overrides = finished_run
    path = out / "spool" / "checkpoint.json"
    saved = json.loads(path.read_text())
    path.write_text(json.dumps(dict(saved, complete=False)))
    spool = out / "spool" / "timeseries.bin"
    spool.write_bytes(spool.read_bytes()[:1000])
    line = _refused_resume(out, fmu_dir, overrides, capsys)
    assert "timeseries.bin holds" in line and "the spool is incomplete" in line


def test_a_new_run_leaves_nothing_of_an_older_one(finished_run, fmu_dir):
    out, overrides = finished_run
    (out / "results.h5").write_bytes(b"an older run's")
    before = (out / "spool" / "checkpoint.json").read_text()
    config = load_config(BOUNCE, dict(overrides, **{"output.record": "statistics"}))
    simulate(config, out, fmu_dir, progress=False)
    assert not (out / "results.h5").exists() and not (out / "timeseries.csv").exists()
    assert (out / "spool" / "checkpoint.json").read_text() != before


def test_resume_of_a_complete_run_returns_its_results(finished_run, fmu_dir):
    out, overrides = finished_run
    config = load_config(BOUNCE, overrides)
    before = (out / "timeseries.csv").read_bytes()
    again = simulate(config, out, fmu_dir, progress=False, resume=True)
    assert (out / "timeseries.csv").read_bytes() == before
    reference = simulate(config, None, fmu_dir, progress=False)
    _assert_same_run(again, reference)


def _csv(path):
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    return rows[0], list(zip(*rows[1:]))


def test_hdf5_round_trips_data_and_metadata(fmu_dir, tmp_path):
    """results.h5, read with h5py alone, holds what the CSV files and units.json hold, and
    the config and summary; open_result gives back the arrays of the run."""
    config = load_config(Path(__file__).parent / "data" / "model2_resonance.toml",
                         {"simulation.stop_time_s": 0.4, "output.format": "both"})
    out = tmp_path / "run"
    result = simulate(config, out, fmu_dir, progress=False)
    units = json.loads((out / "units.json").read_text())
    with h5py.File(out / "results.h5", "r") as h5:
        assert json.loads(h5.attrs["config"]) == config
        assert json.loads(h5.attrs["summary"]) == json.loads((out / "summary.json").read_text())
        for table in ("timeseries", "impacts", "phases", "windows"):
            header, columns = _csv(out / f"{table}.csv")
            assert list(h5[table].keys()) == header         # in the order of the columns
            for name, text in zip(header, columns):
                dataset = h5[table][name]
                assert (dataset.attrs["unit"] or None) == units[f"{table}.csv"][name]
                labels = h5py.check_enum_dtype(dataset.dtype)
                if labels:
                    names = {code: label for label, code in labels.items()}
                    assert [names[c] for c in dataset[()]] == list(text), name
                else:
                    assert np.array_equal(dataset[()], np.array(text, dtype=dataset.dtype)), name
    assert units["timeseries.csv"]["piezo.voltage"] == "V"
    assert units["impacts.csv"]["impulse"] == "N s"
    assert result.summary["impacts"] > 0 and set(result.timeseries["event"]) >= {
        "output", "before_impact", "after_impact", "engage", "disengage"}
    in_memory = simulate(config, None, fmu_dir, progress=False)   # its spool in memory
    loaded = piezofmu.open_result(out)
    _assert_same_run(loaded, in_memory)
    _assert_same_run(result, in_memory)
    assert loaded.config == config and loaded.units == in_memory.units
    assert not (out / "spool" / "timeseries.bin").exists()     # results.h5 holds it


def test_statistics_only_windows_close_against_the_full_record(fmu_dir, tmp_path):
    """Without rows the windows, phases and summary are those of the full record: each
    window's energy is the difference of the harvested energy at its ends, its peak the
    largest |voltage| recorded in it, and its impacts those recorded in it."""
    base = {"simulation.stop_time_s": 1.5, "output.window_s": 0.25}
    full = simulate(load_config(BOUNCE, base), tmp_path / "full", fmu_dir, progress=False)
    stats = simulate(load_config(BOUNCE, dict(base, **{"output.record": "statistics",
                                                       "output.format": "both"})),
                     tmp_path / "stats", fmu_dir, progress=False)
    assert not (tmp_path / "stats" / "timeseries.csv").exists() and len(stats.time) == 0
    with h5py.File(tmp_path / "stats" / "results.h5", "r") as h5:
        assert h5["timeseries/time"].shape == (0,) and "statistics only" in \
            h5["timeseries"].attrs["note"]
    assert np.array_equal(stats.windows, full.windows)
    assert np.array_equal(stats.phases, full.phases)
    for key in ("energy_j", "average_power_w", "impacts", "phases"):
        assert stats.summary[key] == full.summary[key]

    t, energy = full.time, full.timeseries["piezo.energy"]
    voltage = np.abs(full.timeseries["piezo.voltage"])
    output = full.timeseries["event"] == "output"
    w = full.windows
    assert len(w) == 6 and w["start"][0] == 0.0 and w["end"][-1] == t[-1]
    assert np.array_equal(w["start"][1:], w["end"][:-1])
    assert np.allclose(w["end"] - w["start"], 0.25, rtol=0, atol=1e-9)
    for start, end, e, p, peak, impacts in w:
        i = np.flatnonzero(output & (t == start))[0]
        j = np.flatnonzero(output & (t == end))[0]
        assert e == energy[j] - energy[i] and p == e / (end - start)
        assert peak == voltage[i:j + 1].max()
        assert impacts == np.count_nonzero((full.impacts["t"] >= start)
                                           & (full.impacts["t"] < end))
    assert w["impacts"].sum() == full.summary["impacts"] > 0
    assert w["energy_j"].sum() == pytest.approx(full.summary["energy_j"], rel=1e-12)


_COLUMNS = ["time", "event", "piezo.energy"]


def _rows(events):
    """Rows as a RunStore hands them to its observers: tuples, the event as its code."""
    from piezofmu.run.store import EVENTS
    return [(t, EVENTS.index(kind), 10.0 * t * t) for t, kind in events]


def test_phase_tracker_streams_the_phases_and_resumes_from_its_state():
    """Impacts 3 periods apart are free vibration, closer ones rapid impacts, those leading
    into a stick chattering; energy per phase is E(end) - E(start) with E = 10 t^2 J; a
    tracker restored from a mid-run state (pending rapid impacts) continues identically."""
    from piezofmu.run.phases import PHASES, PhaseTracker
    events = [(0.0, "output"), (0.05, "after_impact"), (0.06, "after_impact"),
              (0.065, "after_impact"), (0.066, "stick"), (0.1, "release"),
              (0.11, "after_impact"), (0.2, "output")]
    expected = [("free_vibration", 0.0, 0.05), ("chattering", 0.05, 0.06),
                ("chattering", 0.06, 0.065), ("chattering", 0.065, 0.066),
                ("stick", 0.066, 0.1), ("rapid_impact", 0.1, 0.11),
                ("free_vibration", 0.11, 0.2)]
    whole = PhaseTracker(0.01)
    whole.attach([], _COLUMNS)
    for row in _rows(events):
        whole.row(row)
    whole.finish(0.2)
    assert [(PHASES[p], s, e) for p, s, e in whole.table] == expected
    shares = whole.shares()
    for phase in PHASES:
        spans = [(s, e) for p, s, e in expected if p == phase]
        assert shares[phase]["time_s"] == pytest.approx(sum(e - s for s, e in spans))
        assert shares[phase]["energy_j"] == pytest.approx(sum(10 * (e * e - s * s)
                                                              for s, e in spans))
    assert sum(v["energy_share"] for v in shares.values()) == pytest.approx(1.0, rel=1e-14)

    first = PhaseTracker(0.01)
    first.attach([], _COLUMNS)
    for row in _rows(events[:4]):
        first.row(row)
    assert len(first.pending) == 2              # two rapid impacts not yet classified
    second = PhaseTracker(0.01)
    second.restore(json.loads(json.dumps(first.state())))   # as through checkpoint.json
    second.attach(list(first.table), _COLUMNS)
    for row in _rows(events[4:]):
        second.row(row)
    second.finish(0.2)
    assert list(second.table) == list(whole.table) and second.shares() == shares


def test_decimated_output_keeps_every_event_row(fmu_dir):
    """A 10x coarser output interval on the same 1 ms communication steps: the same impacts
    (times to rounding), every event row, and the smooth record on every tenth row."""
    base = {"simulation.stop_time_s": 1.0, "simulation.output_interval_s": 1e-3,
            "simulation.max_step_s": 1e-3}
    fine = simulate(load_config(BOUNCE, base), None, fmu_dir, progress=False)
    coarse = simulate(load_config(BOUNCE, dict(base, **{"simulation.output_interval_s": 1e-2})),
                      None, fmu_dir, progress=False)
    assert len(coarse.impacts) == len(fine.impacts) > 5
    assert np.allclose(coarse.impacts["t"], fine.impacts["t"], rtol=0, atol=1e-12)
    events = [(f.timeseries["event"] != "output") for f in (fine, coarse)]
    assert np.allclose(coarse.time[events[1]], fine.time[events[0]], rtol=0, atol=1e-12)
    outputs = [f.time[f.timeseries["event"] == "output"] for f in (fine, coarse)]
    assert len(outputs[1]) == 101 and np.allclose(outputs[1], outputs[0][::10], atol=1e-12)
    fine_at = np.isin(np.round(fine.time, 9), np.round(outputs[1], 9)) & (
        fine.timeseries["event"] == "output")
    coarse_out = coarse.timeseries["event"] == "output"
    assert np.allclose(coarse.timeseries["piezo.energy"][coarse_out],
                       fine.timeseries["piezo.energy"][fine_at], rtol=1e-12, atol=0)
    assert coarse.summary["energy_j"] == pytest.approx(fine.summary["energy_j"], rel=1e-12)


def test_resume_under_a_measured_base_motion(fmu_dir, tmp_path):
    """A record drives the beams through the BaseExcitation FMU (steps end at its samples):
    its state is checkpointed with the others and the resumed run equals the whole one."""
    config = EXAMPLES / "model1_record.toml"
    overrides = {"simulation.stop_time_s": 2.0, "output.checkpoint_interval_s": 0.5,
                 "output.checkpoint_wall_s": 0.0}
    out = tmp_path / "killed"
    saved = _kill_when(config, overrides, out, fmu_dir, lambda saved, _: saved["time"] >= 0.5)
    assert saved["time"] < 2.0 and "excitation" in saved["fmus"]
    reference_dir = tmp_path / "uninterrupted"
    reference = simulate(load_config(config, overrides), reference_dir, fmu_dir,
                         progress=False)
    assert reference.summary["impacts"] > 0
    _assert_same_files(out, reference_dir)


def test_checkpoints_after_every_step_leave_the_run_unchanged(fmu_dir, tmp_path):
    """Taking a checkpoint (FMU states serialized, spool synced) between any two steps
    changes nothing of the run: a wall-time interval of 1 ns checkpoints after every step."""
    base = {"simulation.stop_time_s": 0.08, "output.checkpoint_wall_s": 0.0}
    plain = simulate(load_config(BOUNCE, base), tmp_path / "plain", fmu_dir, progress=False)
    dense = simulate(load_config(BOUNCE, dict(base, **{"output.checkpoint_wall_s": 1e-9})),
                     tmp_path / "dense", fmu_dir, progress=False)
    assert len(plain.impacts) >= 1     # the first impact, t = 0.031 s
    _assert_same_run(dense, plain)
    saved = json.loads((tmp_path / "dense" / "spool" / "checkpoint.json").read_text())
    assert saved["complete"] and saved["time"] == pytest.approx(0.08)
    assert not (tmp_path / "plain" / "spool" / "checkpoint.json").exists()


@pytest.mark.parametrize("fields", [[("t", "<f8"), ("event", "<u1"), ("on", "<i1")],
                                    [("t", "<f8"), ("n", "<u4")]],
                         ids=["struct", "numpy"])
def test_the_spool_holds_numpys_bytes_of_its_records(tmp_path, fields):
    """Records packed as they are appended (struct) or converted at a flush (numpy, a
    field type struct is not used for) are numpy's records of those values, across the
    buffer's flushes, on disk and in memory."""
    from piezofmu.run import store
    dtype = np.dtype(fields)
    rows = [tuple(float(i) / 3 if f == "t" else (i % 2) for f, _ in fields)
            for i in range(store.BUFFER_ROWS + 7)]
    for path in (tmp_path / "table.bin", None):
        table = store.Table(path, dtype)
        for row in rows:
            table.append(row)
        assert len(table) == len(rows)
        got = np.concatenate(list(table.chunks()))
        assert got.tobytes() == np.array(rows, dtype).tobytes()
        table.close()
