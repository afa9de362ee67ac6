"""Issue 11, points 9-10: sweeps that end with their process, and exit codes.

9. the sweep's workers exit when its main process is killed (SIGKILL, SIGTERM); --from
   greater than --to is refused;
10. bad paths and options: exit 2 with one line naming the option, never exit 1 with an
    exception's name, and no folder created unasked.
"""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from cli_output import error_line

from piezofmu.cli import main

ROOT = Path(__file__).resolve().parent.parent
BOUNCE = ROOT / "examples" / "model1_bounce.toml"


pytestmark = pytest.mark.usefixtures("use_session_fmus")


# --- 9. sweeps -----------------------------------------------------------------------------

def _children(pid: int) -> set[int]:
    found = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.add(int(entry.name))
    return found


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads processes from /proc (Linux)")
@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_sweep_workers_die_with_the_main_process(fmu_dir, tmp_path, signum):
    process = subprocess.Popen(
        [sys.executable, "-m", "piezofmu.cli", "sweep", str(BOUNCE), "--param",
         "excitation.frequency_hz", "--from", "5", "--to", "10", "--points", "4",
         "--workers", "2", "--set", "simulation.stop_time_s=60", "--fmu-dir", str(fmu_dir),
         "--out", str(tmp_path), "-q"], cwd=ROOT, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    workers = set()
    try:
        while len(workers) < 2:
            assert process.poll() is None and time.monotonic() < deadline
            # forked or spawned workers; not multiprocessing's resource tracker
            workers = {pid for pid in _children(process.pid)
                       if b"resource_tracker" not in _cmdline(pid)}
            time.sleep(0.1)
        time.sleep(1.0)                       # the workers are simulating
        process.send_signal(signum)
        process.wait(timeout=30)
        deadline = time.monotonic() + 10
        while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [pid for pid in workers if _alive(pid)]
    finally:
        for pid in workers:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        if process.poll() is None:
            process.kill()


def test_sweep_from_greater_than_to_is_refused(tmp_path, capsys):
    code = main(["sweep", str(BOUNCE), "--param", "excitation.frequency_hz", "--from", "10",
                 "--to", "5", "--points", "3", "--out", str(tmp_path)])
    assert code == 2
    assert error_line(capsys) == "--from (10) is greater than --to (5): give the range from " \
                                "low to high"
    assert not (tmp_path / "sweep.csv").exists()


# --- 10. exit codes ------------------------------------------------------------------------

@pytest.fixture
def paths(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    latin1 = tmp_path / "latin1.toml"
    latin1.write_bytes(BOUNCE.read_bytes().replace(b"# Model I", "# Modèle I".encode("latin-1")))
    return {"file": a_file, "dir": tmp_path, "latin1": latin1}


CASES = {
    "--out is a file": (["simulate", BOUNCE, "--out", "{file}"], "--out {file} is a file"),
    "--out under a file": (["simulate", BOUNCE, "--out", "{file}/sub"],
                           "--out {file}/sub: {file} is a file, not a folder"),
    "config is a folder": (["simulate", "{dir}", "--out", "{dir}/o"],
                           "config {dir} is a folder, not a TOML file"),
    "config not UTF-8": (["simulate", "{latin1}", "--out", "{dir}/o"],
                         "config {latin1} is not UTF-8 text (byte 5)"),
    "--json is a folder": (["periodic", BOUNCE, "--frequency", "8", "--period", "1",
                            "--json", "{dir}"], "--json {dir} is a folder; give a file name"),
    "export-ssp --out is a folder": (["export-ssp", BOUNCE, "--out", "{dir}"],
                                     "--out {dir} is a folder; give a file name"),
    "--fmu-dir is a file": (["simulate", BOUNCE, "--out", "{dir}/o", "--fmu-dir", "{file}"],
                            "--fmu-dir {file} is a file, not a folder"),
    "--fmu-dir missing": (["direct", "--fmu-dir", "{dir}/nonexistent/fmus"],
                          "--fmu-dir {dir}/nonexistent/fmus does not exist"),
    "d31 overflow": (["simulate", BOUNCE, "--out", "{dir}/o", "--set",
                      "piezo.d31_m_per_v=1e300"], "piezo.d31_m_per_v must be in"),
    "length underflow": (["simulate", BOUNCE, "--out", "{dir}/o", "--set",
                          "piezo.length_m=1e-300"], "piezo.length_m must be in"),
    "direct negative frequency": (["direct", "--frequency", "-5"],
                                  "--frequency must be in (0.0, 10000.0], got -5.0"),
    "direct zero frequency": (["direct", "--frequency", "0"],
                              "--frequency must be in (0.0, 10000.0], got 0.0"),
    "direct nan frequency": (["direct", "--frequency", "nan"],
                             "--frequency must be in (0.0, 10000.0], got nan"),
    "direct zero resistance": (["direct", "--frequency", "10", "--resistance", "0"],
                               "--resistance must be in [0.001, 1000000000000.0], got 0.0"),
    "direct amplitude alone": (["direct", "--amplitude", "0.01"], "--amplitude needs --frequency"),
}


@pytest.mark.parametrize("case", CASES)
def test_bad_paths_and_options_exit_2_naming_them(paths, capsys, case):
    argv, message = CASES[case]
    argv = [str(a).format(**paths) for a in argv]
    assert main(argv) == 2
    assert error_line(capsys).startswith(message.format(**paths))
    assert not (paths["dir"] / "o").exists() and not (paths["dir"] / "nonexistent").exists()


def test_a_sweep_folder_held_by_a_running_process_is_refused(tmp_path, capsys):
    holder = subprocess.Popen(
        [sys.executable, "-c", "import time\nfrom piezofmu.run.outputs import FolderLock\n"
         f"with FolderLock({str(tmp_path)!r}):\n    print('held', flush=True)\n"
         "    time.sleep(60)\n"], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        code = main(["sweep", str(BOUNCE), "--param", "excitation.frequency_hz", "--from", "5",
                     "--to", "6", "--points", "2", "--out", str(tmp_path), "-q"])
        assert code == 2
        assert error_line(capsys) == f"--out {tmp_path} is in use by a running piezofmu " \
                                     f"process (pid {holder.pid}): wait for it, or choose " \
                                     f"another folder"
        assert not (tmp_path / "sweep.csv").exists()
    finally:
        holder.kill()
        holder.wait()


def test_the_sweep_module_is_the_cli_sweep(tmp_path, capsys):
    """``python -m piezofmu.cli.sweep`` runs ``piezofmu sweep`` (one error handling): the
    same checks and lines. Before, it skipped the path checks, and a --fmu-dir that is a
    file ended in a traceback."""
    from piezofmu.cli import sweep as cli_sweep
    not_a_folder = tmp_path / "fmus"
    not_a_folder.write_text("")
    argv = [str(BOUNCE), "--param", "excitation.frequency_hz", "--from", "7", "--to", "8",
            "--points", "2", "--fmu-dir", str(not_a_folder), "--out", str(tmp_path / "out")]
    assert main(["sweep", *argv]) == 2
    line = error_line(capsys)
    assert line == f"--fmu-dir {not_a_folder} is a file, not a folder"
    assert cli_sweep.main(argv) == 2
    assert error_line(capsys) == line
    assert not (tmp_path / "out").exists()
