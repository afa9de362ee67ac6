"""SIGINT/SIGTERM and the exit codes of direct, demo and sweep (README: every command exits
130 with one line saying what was interrupted; a sweep whose points failed never exits 0).

1. a stop during ``direct`` (or the direct part of ``demo``) lands between communication
   steps, never inside the FMU's Python (which made it "fmi2DoStep failed", exit 1);
2. a stop later in ``demo`` names the command, not an empty message;
3. SIGTERM stops ``sweep`` like Ctrl-C: exit 130, the line, finished points kept, --resume;
4. a sweep with failed points exits 1 with one line naming the first point's error.
"""
import csv
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from cli_output import error_line

from piezofmu.cli import main

ROOT = Path(__file__).resolve().parent.parent
BOUNCE = ROOT / "examples" / "model1_bounce.toml"

pytestmark = pytest.mark.usefixtures("use_session_fmus")


def _signal_after(delay_s: float, signum=signal.SIGINT) -> threading.Timer:
    """``signum`` to this process after ``delay_s``; Python runs the handler in the main
    thread, wherever it is then (inside an FMU's doStep, too)."""
    timer = threading.Timer(delay_s, os.kill, (os.getpid(), signum))
    timer.start()
    return timer


def test_direct_stopped_between_steps_exits_130_naming_the_run(capsys):
    """Before: about 6 of 10 such stops gave exit 1 'fmi2DoStep failed with status 4'."""
    line = re.compile(r"piezofmu: direct: directly excited bimorph at [0-9.]+ Hz interrupted "
                      r"at t = ([0-9.e+-]+) s")
    assert main(["direct", "-q"]) == 0     # imports done: the signals land in the runs
    capsys.readouterr()
    stopped = in_a_run = 0
    for delay in (0.03, 0.06, 0.09, 0.12, 0.15, 0.18, 0.21, 0.24):
        timer = _signal_after(delay)
        try:
            code = main(["direct"])
        finally:
            timer.join()
        err = capsys.readouterr().err.strip().splitlines()
        if code == 0:           # the four runs ended before the signal (a slow start)
            assert err == []
            continue
        assert code == 130 and len(err) == 1, err
        stopped += 1
        if err[0] == "piezofmu: direct interrupted by SIGINT":   # between two runs
            continue
        match = line.fullmatch(err[0])
        assert match, err[0]
        assert 0.0 <= float(match.group(1)) <= 40 / 1.6 + 1e-9     # within the 40 periods
        in_a_run += 1
    assert stopped >= 4 and in_a_run >= 3   # the runs last ~0.5 s: most delays land inside


def test_demo_stopped_after_its_runs_says_demo_was_interrupted(tmp_path, capsys, monkeypatch):
    """The stop lands while the demo plots (no FMU running): the CLI-level handler."""
    from piezofmu.run import figures

    def plot_then_get_stopped(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(5.0)         # the handler raises here
        raise AssertionError("the signal was not handled")
    monkeypatch.setattr(figures, "tip_displacements", plot_then_get_stopped)
    code = main(["demo", "-q", "--out", str(tmp_path), "--set",
                 "simulation.stop_time_s=2"])
    assert code == 130
    assert capsys.readouterr().err.strip().splitlines() == ["piezofmu: demo interrupted by "
                                                            "SIGINT"]


def test_demo_stopped_in_a_run_names_the_run_and_its_folder(tmp_path, capsys):
    timer = _signal_after(0.5, signal.SIGTERM)
    try:
        code = main(["demo", "-q", "--out", str(tmp_path), "--set",
                     "simulation.stop_time_s=60"])
    finally:
        timer.join()
    assert code == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    match = re.fullmatch(r"piezofmu: demo: run 'controlled' interrupted at t = ([0-9.e+-]+) s; "
                         r"what was simulated is in (.+)", err[0])
    assert match and Path(match.group(2)) == tmp_path / "controlled", err[0]
    assert 0.0 < float(match.group(1)) < 60.0


def _sweep(out, *extra):
    return [sys.executable, "-m", "piezofmu.cli", "sweep", str(BOUNCE), "--param",
            "excitation.frequency_hz", "--from", "7", "--to", "9", "--points", "6",
            "--workers", "2", "--set", "simulation.stop_time_s=12", "--out", str(out), "-q",
            *extra]


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def test_sweep_sigterm_exits_130_keeps_points_and_resumes(tmp_path):
    results = tmp_path / "sweep.csv"
    process = subprocess.Popen(_sweep(tmp_path), cwd=ROOT, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (results.exists() and len(_rows(results)) >= 1):   # a point finished
            assert process.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130
    assert err.strip().splitlines() == [f"piezofmu: sweep interrupted by SIGTERM; the finished "
                                        f"points are in {results} (go on with --resume)"]
    kept = _rows(results)
    assert 1 <= len(kept) < 6 and all(row["error"] == "" for row in kept)
    resumed = subprocess.run(_sweep(tmp_path, "--resume"), cwd=ROOT, capture_output=True,
                             text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    rows = _rows(results)
    assert len(rows) == 6 and all(row["error"] == "" for row in rows)
    by_index = {row["index"]: row for row in rows}
    assert all(by_index[row["index"]] == row for row in kept)      # kept as they were


def _failing_sweep(monkeypatch, errors):
    """The CLI over a sweep whose points ended with ``errors`` (None: a good point)."""
    from piezofmu.cli import sweep as cli_sweep
    rows = [{"index": i, "excitation.frequency_hz": 7.0 + i, "average_power_w":
             None if error else 1e-4, "error": error, "warnings": None}
            for i, error in enumerate(errors)]
    monkeypatch.setattr(cli_sweep, "run_sweep", lambda *args, **kwargs: rows)
    monkeypatch.setattr(cli_sweep, "plot_sweep", lambda *args, **kwargs: [])


def test_sweep_whose_every_point_failed_exits_1(tmp_path, capsys, monkeypatch):
    _failing_sweep(monkeypatch, ["FmuError: PiezoBimorph: bad", "FmuError: other"])
    code = main(["sweep", str(BOUNCE), "--param", "excitation.frequency_hz", "--from", "7",
                 "--to", "8", "--points", "2", "--out", str(tmp_path), "-q"])
    assert code == 1
    assert error_line(capsys) == "all 2 points failed; first: point 0: FmuError: " \
                                 "PiezoBimorph: bad"


def test_sweep_with_some_failed_points_exits_1(tmp_path, capsys, monkeypatch):
    _failing_sweep(monkeypatch, [None, "FmuError: bad", None])
    code = main(["sweep", str(BOUNCE), "--param", "excitation.frequency_hz", "--from", "7",
                 "--to", "9", "--points", "3", "--out", str(tmp_path), "-q"])
    assert code == 1
    assert error_line(capsys) == (f"1 of 3 points failed (marked in the error column of "
                                  f"{tmp_path / 'sweep.csv'}; the others are valid); first: "
                                  f"point 1: FmuError: bad")


def _children(pid: int) -> list:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return path.read_text().split() if path.exists() else []


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
def test_brute_force_sigterm_ends_its_workers_at_once(tmp_path):
    """SIGTERM while bifurcation --brute-force's pool runs segments of minutes: exit 130 at
    once (the workers are ended, not waited for), and no worker outlives it."""
    cmd = [sys.executable, "-m", "piezofmu", "bifurcation", str(ROOT / "examples" /
           "model3_pluck.toml"), "--from", "10.3", "--to", "10.45", "--brute-force",
           "--points", "4", "--transient", "100000", "--record", "10", "--workers", "2",
           "--out", str(tmp_path / "bf"), "-q"]
    process = subprocess.Popen(cmd, cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while len(_children(process.pid)) < 2:        # the pool's workers are up
            assert process.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        workers = _children(process.pid)
        time.sleep(1.0)
        sent = time.monotonic()
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=60)
        took = time.monotonic() - sent
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130, err
    assert err.strip().splitlines()[-1] == "piezofmu: bifurcation interrupted by SIGTERM"
    assert took < 10.0
    time.sleep(0.5)
    assert not any(Path(f"/proc/{pid}").exists() and "zombie" not in
                   Path(f"/proc/{pid}/status").read_text().lower() for pid in workers)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("entry", ["script", "module", "sweep module"])
def test_a_stop_while_the_command_imports_exits_130_with_its_line(tmp_path, signum, entry):
    """Stopped while Python imports numpy, before the command line is parsed (the first
    ~0.3 s): exit 130 and the one line, not a traceback (SIGINT) or a silent end (SIGTERM).
    ``-X importtime`` tells when numpy is being imported. ``python -m piezofmu.cli.sweep``
    imports numpy in its own module, before ``main``."""
    command = "sweep" if entry == "sweep module" else "simulate"
    start = {"script": [str(Path(sys.executable).with_name("piezofmu")), "simulate"],
             "module": ["-m", "piezofmu", "simulate"],
             "sweep module": ["-m", "piezofmu.cli.sweep"]}[entry]
    sweep = ["--param", "excitation.frequency_hz", "--from", "7", "--to", "8", "--points",
             "2"] if command == "sweep" else []
    process = subprocess.Popen([sys.executable, "-X", "importtime", *start, str(BOUNCE),
                                *sweep, "--out", str(tmp_path / "out"), "-q"],
                               cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               text=True)
    try:
        lines = []
        for line in process.stderr:
            lines.append(line)
            if line.rsplit("|", 1)[-1].strip().startswith("numpy"):
                process.send_signal(signum)
                break
        _, rest = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    said = [line for line in lines + rest.splitlines(keepends=True)
            if not line.startswith("import time:")]
    name = signal.Signals(signum).name
    assert process.returncode == 130, "".join(said)
    assert said == [f"piezofmu: {command} interrupted by {name}\n"]
    assert not (tmp_path / "out").exists()


def _as_the_command(tmp_path, body: str) -> Path:
    """A script named ``piezofmu`` (as the installed command is) that runs ``body``, then
    ``piezofmu simulate BOUNCE --out <tmp>/out -q`` through ``main``."""
    script = tmp_path / "piezofmu"
    script.write_text("import os, signal, sys, threading\n" + body + "\n"
                      "from piezofmu.cli import main\n"
                      f"sys.exit(main(['simulate', {str(BOUNCE)!r}, '--out', "
                      f"{str(tmp_path / 'out')!r}, '-q', '--set', "
                      "'simulation.stop_time_s=0.5']))\n")
    return script


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_before_main_runs_exits_130_with_its_line(tmp_path, signum):
    """A stop that lands after the CLI module is imported and before ``main`` installs its
    handler (the command's imports): noted, and ``main`` ends with exit 130 and its line,
    not a traceback (SIGINT) or a silent end (SIGTERM). Deterministic: the script signals
    itself between the import and the call."""
    script = _as_the_command(tmp_path, "")
    text = script.read_text().replace(
        "from piezofmu.cli import main\n",
        f"from piezofmu.cli import main\nos.kill(os.getpid(), {int(signum)})\n")
    script.write_text(text)
    done = subprocess.run([sys.executable, str(script)], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    name = signal.Signals(signum).name
    assert done.returncode == 130, done.stderr
    assert done.stderr == f"piezofmu: simulate interrupted by {name}\n"
    assert not (tmp_path / "out").exists()


def test_a_signal_the_caller_ignores_stays_ignored(tmp_path):
    """A background job of a shell without job control starts with SIGINT ignored: the
    command keeps ignoring it (a SIGINT during the run, 0.2 s after main starts, changes
    nothing) and the run ends normally, exit 0."""
    script = _as_the_command(tmp_path, (
        "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
        "threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGINT)).start()"))
    done = subprocess.run([sys.executable, str(script)], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "out" / "summary.json").is_file()


def test_another_program_that_imports_the_cli_keeps_its_signals(tmp_path):
    """``python -m foo`` whose package imports ``piezofmu.cli`` is not the piezofmu command:
    its Ctrl-C stays Python's (a KeyboardInterrupt), not noted for a ``main`` that never
    runs (which left the program unstoppable by SIGINT and SIGTERM)."""
    package = tmp_path / "foo"
    package.mkdir()
    (package / "__init__.py").write_text("import piezofmu.cli\n")
    (package / "__main__.py").write_text(
        "import os, signal, time\n"
        "print(signal.getsignal(signal.SIGINT) is signal.default_int_handler, flush=True)\n"
        "os.kill(os.getpid(), signal.SIGINT)\n"
        "time.sleep(5)\n")
    done = subprocess.run([sys.executable, "-m", "foo"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120,
                          env=dict(os.environ, PYTHONPATH=os.pathsep.join(
                              [str(tmp_path), *sys.path])))
    assert done.stdout == "True\n"
    assert done.returncode == -signal.SIGINT                    # Python's own end of it
    assert done.stderr.rstrip().endswith("KeyboardInterrupt")
