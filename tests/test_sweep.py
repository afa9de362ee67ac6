"""Parameter sweeps: process pool and Dask give what ``simulate`` gives; kill and resume
gives the same file as an uninterrupted sweep; bad input fails before any work."""
import json
import multiprocessing
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from piezofmu.cli import sweep as sweep_cli
from piezofmu.studies import sweep
from piezofmu.studies.sweep import runners
from piezofmu.run.config import ConfigError, load_config
from piezofmu.run.simulation import simulate
from piezofmu.studies.sweep import axis_values, plot_sweep, run_sweep

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "examples" / "model1_bounce.toml"
SHORT = {"simulation.stop_time_s": 0.2}
FREQUENCIES = [5.0, 6.5, 8.0, 9.5]


@pytest.fixture(scope="module")
def pool_sweep(fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("pool")
    rows = run_sweep(CONFIG, [("excitation.frequency_hz", FREQUENCIES)], out / "sweep.csv",
                     overrides=SHORT, workers=2, progress=False, fmu_dir=fmu_dir)
    return rows, out


def test_pool_sweep_equals_simulate(pool_sweep, fmu_dir):
    rows, out = pool_sweep
    assert [row["index"] for row in rows] == [0, 1, 2, 3]
    assert [row["excitation.frequency_hz"] for row in rows] == FREQUENCIES
    for row, frequency in zip(rows, FREQUENCIES):
        result = simulate(load_config(CONFIG, {**SHORT, "excitation.frequency_hz": frequency}),
                          fmu_dir=fmu_dir)
        assert row["error"] is None and result.error is None
        assert row["average_power_w"] == result.summary["average_power_w"]
        assert row["energy_j"] == result.summary["energy_j"]
        assert row["impacts"] == result.summary["impacts"]
        assert row["peak_voltage_v"] == np.max(np.abs(result.timeseries["piezo.voltage"]))
    lines = (out / "sweep.csv").read_text().splitlines()
    assert lines[0] == ("index,excitation.frequency_hz,average_power_w,energy_j,impacts,"
                        "peak_voltage_v,error,warnings")
    assert lines[1].split(",")[2] == repr(rows[0]["average_power_w"])
    assert len(lines) == 5
    paths = plot_sweep(rows, [("excitation.frequency_hz", FREQUENCIES)], out)
    assert {p.name for p in paths} == {"sweep.png", "sweep.svg"}
    assert all(p.stat().st_size > 1000 for p in paths)


def test_one_worker_gives_what_two_give_and_the_workers_clean_up(pool_sweep, fmu_dir,
                                                                 tmp_path):
    """workers=1 and workers=2: the same rows and the same file. ``timings`` has every
    point once, as a worker process measured it; the workers end without the interpreter's
    teardown, but after their exit handlers: no temporary FMU extraction of theirs is left;
    they used the cache folder's one persistent extraction per FMU (made by ``pool_sweep``)."""
    import tempfile
    from piezofmu.cosim.library import _PREFIX
    from piezofmu.packaging.cache import EXTRACTED, persistent_extraction

    extracted = fmu_dir / EXTRACTED
    made = {p.name: p.stat().st_mtime_ns for p in extracted.iterdir()}
    assert {persistent_extraction(fmu_dir / f"{n}.fmu").name
            for n in ("DrivingBeam", "PiezoBimorph")} <= set(made)

    rows, out = pool_sweep
    timings = []
    before = time.time()
    got = run_sweep(CONFIG, [("excitation.frequency_hz", FREQUENCIES)], tmp_path / "sweep.csv",
                    overrides=SHORT, workers=1, progress=False, fmu_dir=fmu_dir,
                    timings=timings)
    assert got == rows
    assert (tmp_path / "sweep.csv").read_bytes() == (out / "sweep.csv").read_bytes()
    assert sorted(t["index"] for t in timings) == [0, 1, 2, 3]
    (pid,) = {t["pid"] for t in timings}
    assert pid != os.getpid()
    assert all(before < t["start"] < t["end"] < time.time() for t in timings)
    assert not list(Path(tempfile.gettempdir()).glob(f"{_PREFIX}{pid}-*"))
    assert {p.name: p.stat().st_mtime_ns for p in extracted.iterdir()} == made   # reused
    assert multiprocessing.active_children() == []

    # a resume with every point done: the workers started at once are stopped, none runs
    timings.clear()
    again = run_sweep(CONFIG, [("excitation.frequency_hz", FREQUENCIES)],
                      tmp_path / "sweep.csv", overrides=SHORT, workers=2, resume=True,
                      progress=False, fmu_dir=fmu_dir, timings=timings)
    assert again == rows and timings == []
    assert multiprocessing.active_children() == []


def test_forked_workers_give_the_rows_of_spawned_ones(pool_sweep, own_fmu_dir, tmp_path):
    """A fresh process (one thread, no FMU loaded) forks its workers: they start without
    importing numpy, scipy and fmpy again, give the same rows as the workers of
    ``pool_sweep``, and remove their FMU extractions (the user's own FMU folder: per
    process) though a forked process skips atexit. A process that has loaded an FMU
    spawns them."""
    fmu_dir = own_fmu_dir
    import tempfile
    import textwrap
    from piezofmu.cosim.instance import FmuInstance
    from piezofmu.cosim.library import _PREFIX

    script = textwrap.dedent(f"""
        import json
        from piezofmu.studies.sweep import run_sweep
        from piezofmu.studies.sweep.runners import worker_start_method
        method, timings = worker_start_method(), []
        rows = run_sweep({str(CONFIG)!r}, [("excitation.frequency_hz", {FREQUENCIES!r})],
                         {str(tmp_path / "sweep.csv")!r}, overrides={SHORT!r}, workers=2,
                         progress=False, fmu_dir={str(fmu_dir)!r}, timings=timings)
        print(json.dumps({{"method": method, "rows": rows,
                           "pids": sorted({{t["pid"] for t in timings}})}}, default=float))
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout.strip().splitlines()[-1])
    assert got["method"] == "fork"
    rows, out = pool_sweep
    assert got["rows"] == json.loads(json.dumps(rows, default=float))
    assert (tmp_path / "sweep.csv").read_bytes() == (out / "sweep.csv").read_bytes()
    assert got["pids"] and all(not list(Path(tempfile.gettempdir()).glob(f"{_PREFIX}{pid}-*"))
                               for pid in got["pids"])
    FmuInstance(fmu_dir / "DrivingBeam.fmu", "loaded").close()
    assert runners.worker_start_method() == "spawn"


def test_a_bad_later_point_stops_the_workers_started_for_the_sweep(fmu_dir, tmp_path):
    """The workers start once the first point's config is valid; a later point's bad
    value is refused (naming it) before any point runs, and they are stopped."""
    with pytest.raises(ConfigError, match=r"contact\.gap_m"):
        run_sweep(CONFIG, [("contact.gap_m", [0.001, -0.001])], tmp_path / "sweep.csv",
                  overrides=SHORT, workers=2, progress=False, fmu_dir=fmu_dir)
    assert multiprocessing.active_children() == []
    assert not (tmp_path / "sweep.csv").exists()


def test_a_worker_loads_the_fmus_of_the_first_point_before_it(fmu_dir, tmp_path):
    """The workers start before the points are validated; their first task waits for the
    first point's config (runners.warm_up) and runs it for one step: the FMUs it
    uses (model I: the driving beam and the bimorph) are loaded before any point, off its
    clock. Where the FMUs are not built the worker neither builds nor loads any; a pool
    closed without a warm-up does not wait for one."""
    import threading
    from piezofmu.cosim import instance
    config = load_config(CONFIG, SHORT)
    for folder, loaded in ((fmu_dir, 2), (tmp_path / "no-fmus", 0)):
        pool = runners.start_local(1, 4)
        try:
            runners.warm_up(pool, config, folder)
            assert pool.submit(instance.loaded_fmus).result(timeout=120) == loaded
        finally:
            runners.close_local(pool, stop=False)
    assert not (tmp_path / "no-fmus").exists()
    pool = runners.start_local(2, 4)
    closing = threading.Thread(target=runners.close_local, args=(pool, False))
    closing.start()
    closing.join(timeout=120)
    assert not closing.is_alive()
    assert multiprocessing.active_children() == []


def test_dask_cluster_equals_pool(pool_sweep, fmu_dir, tmp_path):
    distributed = pytest.importorskip("distributed")
    rows, _ = pool_sweep
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None, silence_logs=40) as cluster:
        got = run_sweep(CONFIG, [("excitation.frequency_hz", FREQUENCIES)],
                        tmp_path / "sweep.csv", overrides=SHORT,
                        scheduler=cluster.scheduler_address, progress=False, fmu_dir=fmu_dir)
    assert got == rows
    assert (tmp_path / "sweep.csv").read_bytes() == (pool_sweep[1] / "sweep.csv").read_bytes()


def _data_rows(path: Path) -> int:
    try:
        text = path.read_text()
    except FileNotFoundError:
        return 0
    return max(0, text.count("\n") - 1)


def test_killed_then_resumed_equals_uninterrupted(fmu_dir, tmp_path):
    points = 6
    values = axis_values(5.0, 10.0, points)
    overrides = {"simulation.stop_time_s": 1.5}
    killed = tmp_path / "killed"
    command = [sys.executable, "-m", "piezofmu.cli.sweep", str(CONFIG),
               "--param", "excitation.frequency_hz", "--from", "5", "--to", "10",
               "--points", str(points), "--set", "simulation.stop_time_s=1.5",
               "--workers", "1", "--fmu-dir", str(fmu_dir), "--out", str(killed)]
    process = subprocess.Popen(command, cwd=ROOT, start_new_session=True,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    results = killed / "sweep.csv"
    deadline = time.monotonic() + 90
    try:
        while _data_rows(results) < 1 and process.poll() is None:
            assert time.monotonic() < deadline, "the sweep wrote no row in time"
            time.sleep(0.005)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)   # the sweep and its worker process
        process.wait()
    assert process.returncode == -signal.SIGKILL, process.stderr.read().decode()
    process.stderr.close()
    before = _data_rows(results)
    assert 1 <= before < points

    resumed = run_sweep(CONFIG, [("excitation.frequency_hz", values)], results,
                        overrides=overrides, workers=2, resume=True, progress=False,
                        fmu_dir=fmu_dir)
    history = json.loads((killed / "sweep.csv.meta.json").read_text())["history"]
    assert len(history) == 2 and history[0]["complete"] is False   # the killed run
    assert history[-1] == {"skipped": before, "computed": points - before, "complete": True}

    whole = run_sweep(CONFIG, [("excitation.frequency_hz", values)],
                      tmp_path / "whole" / "sweep.csv", overrides=overrides, workers=2,
                      progress=False, fmu_dir=fmu_dir)
    assert resumed == whole
    assert results.read_bytes() == (tmp_path / "whole" / "sweep.csv").read_bytes()


def test_resume_keeps_rows_and_computes_only_missing(pool_sweep, fmu_dir, tmp_path):
    rows, out = pool_sweep
    results = tmp_path / "sweep.csv"
    shutil.copy(out / "sweep.csv.meta.json", tmp_path / "sweep.csv.meta.json")
    lines = (out / "sweep.csv").read_text().splitlines(keepends=True)
    # row 0 edited (a recomputation would restore it), row 2 missing, row 3 first, and a
    # line cut by a kill while it was written
    edited = lines[1].rsplit(",", 2)[0] + ',"FmuError: edited, ""by hand""",\n'
    results.write_text(lines[0] + lines[4] + edited + lines[2] + lines[3][:12])
    got = run_sweep(CONFIG, [("excitation.frequency_hz", FREQUENCIES)], results,
                    overrides=SHORT, workers=1, resume=True, progress=False, fmu_dir=fmu_dir)
    assert got[0]["error"] == 'FmuError: edited, "by hand"'
    assert got[1:] == rows[1:]
    history = json.loads((tmp_path / "sweep.csv.meta.json").read_text())["history"]
    assert history[-1] == {"skipped": 3, "computed": 1, "complete": True}
    text = results.read_text()
    assert text == lines[0] + edited + "".join(lines[2:])
    # nothing left to do: resuming again computes nothing and changes nothing
    again = run_sweep(CONFIG, [("excitation.frequency_hz", FREQUENCIES)], results,
                      overrides=SHORT, resume=True, progress=False, fmu_dir=fmu_dir)
    assert again == got and results.read_text() == text
    assert json.loads((tmp_path / "sweep.csv.meta.json").read_text())["history"][-1] == \
        {"skipped": 4, "computed": 0, "complete": True}


def test_resume_refuses_another_sweep(pool_sweep, fmu_dir, tmp_path):
    _, out = pool_sweep
    for name in ("sweep.csv", "sweep.csv.meta.json"):
        shutil.copy(out / name, tmp_path / name)
    original = (tmp_path / "sweep.csv").read_bytes()
    cases = [([("excitation.frequency_hz", FREQUENCIES[:3])], SHORT, "axes"),
             ([("excitation.frequency_hz", FREQUENCIES)], {"simulation.stop_time_s": 0.3},
              "overrides"),
             ([("contact.gap_m", [0.001, 0.002])], SHORT, "axes")]
    for axes, overrides, what in cases:
        with pytest.raises(ConfigError, match=f"different sweep.*{what}"):
            run_sweep(CONFIG, axes, tmp_path / "sweep.csv", overrides=overrides,
                      resume=True, progress=False, fmu_dir=fmu_dir)
    (tmp_path / "sweep.csv.meta.json").unlink()
    with pytest.raises(ConfigError, match="no sweep signature"):
        run_sweep(CONFIG, [("excitation.frequency_hz", FREQUENCIES)], tmp_path / "sweep.csv",
                  overrides=SHORT, resume=True, progress=False, fmu_dir=fmu_dir)
    assert (tmp_path / "sweep.csv").read_bytes() == original


def test_2d_grid_and_heat_map(fmu_dir, tmp_path):
    axes = [("excitation.frequency_hz", [6.0, 9.0]), ("contact.gap_m", [0.0008, 0.0015])]
    rows = run_sweep(CONFIG, axes, tmp_path / "sweep.csv", overrides=SHORT, workers=2,
                     progress=False, fmu_dir=fmu_dir)
    assert [(r["index"], r["excitation.frequency_hz"], r["contact.gap_m"]) for r in rows] == \
        [(0, 6.0, 0.0008), (1, 6.0, 0.0015), (2, 9.0, 0.0008), (3, 9.0, 0.0015)]
    assert all(r["error"] is None and r["average_power_w"] > 0 for r in rows)
    assert len({r["average_power_w"] for r in rows}) == 4
    paths = plot_sweep(rows, axes, tmp_path / "plots")
    assert {p.name for p in paths} == {"sweep_heatmap.png", "sweep_heatmap.svg"}
    assert all(p.stat().st_size > 1000 for p in paths)
    assert (tmp_path / "plots" / "sweep_heatmap.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_key_or_range_fails_before_any_work(tmp_path, monkeypatch):
    def no_work(*args, **kwargs):
        raise AssertionError("work started before validation")
    monkeypatch.setattr(sweep, "_run_local", no_work)
    monkeypatch.setattr(sweep, "_run_dask", no_work)
    # modules that bind ensure_fmus by name at import: imported first, so that none the CLI
    # below loads keeps the stand-in after the test (it broke a later test's SSP export)
    import piezofmu.packaging.ssp  # noqa: F401
    import piezofmu.studies.demo  # noqa: F401
    monkeypatch.setattr("piezofmu.packaging.cache.ensure_fmus", no_work)
    results = tmp_path / "sweep.csv"
    cases = [([("excitation.freq_hz", [5.0, 6.0])], "excitation.freq_hz"),
             ([("nosection.gap_m", [5.0])], "nosection.gap_m"),
             ([("contact.gap_m", [0.001, -0.001])], "contact.gap_m"),
             ([("excitation.frequency_hz", [5.0]), ("contact.restitution", [0.5, 1.5])],
              "contact.restitution"),
             ([("contact.mode", ["bounce", "sideways"])], "contact.mode"),
             ([("excitation.frequency_hz", [])], "excitation.frequency_hz"),
             ([("excitation.frequency_hz", [5.0, 5.0])], "excitation.frequency_hz")]
    for axes, key in cases:
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            run_sweep(CONFIG, axes, results, overrides=SHORT, progress=False)
    with pytest.raises(ConfigError, match=r"simulation\.stop_tim\b"):
        run_sweep(CONFIG, [("excitation.frequency_hz", [5.0])], results,
                  overrides={"simulation.stop_tim": 1.0}, progress=False)
    # the results file's size guard is the API's, not only the CLI's: 2 x 3 points; its
    # message names run_sweep's parameters (the CLI's name its options: test_outputs.py)
    with pytest.raises(ConfigError, match=r"^axes: 6 sweep points \(sweep\.csv about "
                                          r"1\.44e-06 GB.* exceed the limit of 1e-06 GB: "
                                          r"fewer points, or raise max_output_gb$"):
        run_sweep(CONFIG, [("excitation.frequency_hz", [5.0, 6.0]),
                           ("contact.gap_m", [0.001, 0.002, 0.003])], results,
                  overrides=SHORT, progress=False, max_output_gb=1e-6)
    assert not results.exists()

    def cli(*extra):
        return sweep_cli.main([str(CONFIG), "--out", str(tmp_path / "cli"), *extra])
    assert cli("--param", "excitation.frequency", "--from", "1", "--to", "2",
               "--points", "3") == 2
    assert cli("--param", "excitation.frequency_hz", "--from", "-1", "--to", "2",
               "--points", "3") == 2
    assert cli("--param", "excitation.frequency_hz", "--from", "1", "--to", "2",
               "--points", "0") == 2
    assert cli("--param", "excitation.frequency_hz", "--from", "1", "--to", "1",
               "--points", "3") == 2
    assert cli("--param", "excitation.frequency_hz", "--from", "0", "--to", "2",
               "--points", "3", "--log") == 2
    assert cli("--param", "excitation.frequency_hz", "--from", "x", "--to", "2",
               "--points", "3") == 2
    assert cli("--param", "excitation.frequency_hz", "--from", "1", "--to", "2",
               "--points", "2", "--param2", "contact.gap_m", "--from2", "0.001") == 2
    assert not (tmp_path / "cli").exists()
    with pytest.raises(ConfigError, match=r"contact\.gap_m.*>= 1"):
        sweep.axis_values(0.0, 1.0, 0, key="contact.gap_m")


def test_axis_values():
    assert axis_values(5.0, 10.0, 3) == [5.0, 7.5, 10.0]
    assert axis_values(2.0, 2.0, 1) == [2.0]
    logs = axis_values(1e3, 1e5, 3, log=True)
    assert logs[0] == 1e3 and logs[-1] == 1e5 and logs[1] == pytest.approx(1e4)
    assert axis_values(10.0, 5.0, 2) == [10.0, 5.0]


def test_failed_point_is_recorded_not_raised(fmu_dir):
    config = load_config(CONFIG, SHORT)
    broken = {k: v for k, v in config.items() if k != "contact"}
    spec = runners._fmu_spec(Path(fmu_dir))
    out = runners.run_point(broken, spec)
    assert out["error"] and out["average_power_w"] is None and "\n" not in out["error"]
    good = runners.run_point(config, spec)
    assert good["error"] is None and good["average_power_w"] > 0


def test_worker_without_the_folder_uses_sent_fmu_bytes(fmu_dir, tmp_path, monkeypatch):
    monkeypatch.setattr(runners.tempfile, "gettempdir", lambda: str(tmp_path))
    monkeypatch.setattr(runners, "_local_fmus", {})
    spec = {**runners._fmu_spec(Path(fmu_dir)), "dir": str(tmp_path / "not-here")}
    with pytest.raises(RuntimeError, match="not visible"):
        runners._worker_fmu_dir(spec, None)
    folder = Path(runners._worker_fmu_dir(spec, runners._fmu_bytes(Path(fmu_dir))))
    assert folder.parent == tmp_path
    for name in ("DrivingBeam", "PiezoBimorph", "ImpactController"):
        assert (folder / f"{name}.fmu").read_bytes() == (Path(fmu_dir) / f"{name}.fmu") \
            .read_bytes()
