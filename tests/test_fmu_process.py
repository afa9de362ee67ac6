"""The FMUs in a process: two builds side by side, a clean exit every time, and building
them on a machine without a C compiler (the shim ships compiled)."""
import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

from piezofmu.cosim.instance import FmuInstance
from piezofmu.packaging import build

ROOT = Path(__file__).resolve().parent.parent
FMI2_ERROR = 3


def python_env(**extra):
    return dict(os.environ, PYTHONPATH=str(ROOT), **extra)


def run_python(script, *args, env=None, timeout=180, cwd=ROOT):
    return subprocess.run([sys.executable, "-c", script, *map(str, args)],
                          env=env or python_env(), capture_output=True, text=True,
                          timeout=timeout, cwd=cwd)


# --- two builds in one process -------------------------------------------------------------

TWO_BUILDS = textwrap.dedent("""
    import json, sys
    import piezofmu
    from piezofmu.cosim.instance import FmuInstance
    p = dict(base_amplitude=1e-3, base_frequency=12.5)
    installed = FmuInstance(sys.argv[1], parameters=p)
    changed = FmuInstance(sys.argv[2], parameters=p)
    again = FmuInstance(sys.argv[1], parameters=p)   # after the changed one was loaded
    rows = []
    for _ in range(20):
        for i in (installed, changed, again):
            i.step(1e-3)
        rows.append([installed.get("z"), changed.get("z"), again.get("z")])
    print(json.dumps(rows))
""")


def test_two_builds_of_one_fmu_run_their_own_code(fmu_dir, tmp_path):
    """A DrivingBeam built from changed sources (its z output shifted by exactly 1 m, in the
    one home of the outputs' operations, which the slave's steps and the status shim's
    armed steps both evaluate) next to the session's build, in one process: each instance
    runs its own build's code, armed steps included."""
    copy = tmp_path / "changed"
    shutil.copytree(ROOT / "piezofmu", copy / "piezofmu",
                    ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "fmu_sources", copy / "fmu_sources")
    physics = copy / "piezofmu" / "physics" / "subsystem.py"
    text = physics.read_text()
    z = "[(0, Q_, 0, t), (0, zb, 0, be)],"
    assert text.count(z) == 1
    physics.write_text(text.replace(z, "[(0, Q_, 0, t), (0, zb, 0, be), (3, 0, 0, 1.0)],"))
    done = run_python("from piezofmu.packaging.build import build_one; import sys, pathlib; "
                      "print(build_one('DrivingBeam', pathlib.Path(sys.argv[1])))",
                      tmp_path, env=dict(os.environ, PYTHONPATH=str(copy)), cwd=copy)
    assert done.returncode == 0, done.stderr
    changed = tmp_path / "DrivingBeam.fmu"

    done = run_python(TWO_BUILDS, fmu_dir / "DrivingBeam.fmu", changed)
    assert done.returncode == 0, done.stderr
    import json
    rows = json.loads(done.stdout.splitlines()[-1])
    for installed, shifted, again in rows:
        assert shifted == installed + 1.0
        assert again == installed
    assert rows[-1][0] != rows[0][0]


# --- clean exit ------------------------------------------------------------------------------

RESET_AND_STEP = textwrap.dedent("""
    import sys
    import piezofmu
    from piezofmu.cosim.instance import FmuInstance
    d = sys.argv[1]
    instances = [FmuInstance(d + "/" + n + ".fmu") for n in
                 ("DrivingBeam", "PiezoBimorph", "ImpactController", "ContactForce")]
    for inst in instances:
        for _ in range(3):
            inst.step(1e-3)
        inst.fmu.reset()
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        inst.fmu.exitInitializationMode()
        inst.time = 0.0
        inst.step(1e-3)
    instances[0].close()          # one freed, the others left to the process exit
    print("done")
    sys.exit(int(sys.argv[2]))
""")


def test_a_script_that_used_the_fmus_exits_with_its_own_status(fmu_dir):
    """20 runs of a reset-and-step script: every one exits with the status it asked for
    (pythonfmu's library alone double-frees its interpreter guard at exit)."""
    codes = []
    for run in range(20):
        wanted = 0 if run % 2 == 0 else 5
        done = run_python(RESET_AND_STEP, fmu_dir, wanted)
        codes.append((done.returncode, wanted))
        assert done.stdout.strip() == "done", done.stderr
    assert all(code == wanted for code, wanted in codes), codes


@pytest.mark.skipif(not shutil.which("valgrind") or not os.environ.get("PIEZOFMU_VALGRIND"),
                    reason="opt-in, about 2.5 min: PIEZOFMU_VALGRIND=1 (and valgrind)")
def test_no_invalid_read_at_exit_under_valgrind(fmu_dir):
    """What the crashes came from: the read of freed memory in pythonfmu's
    finalizePythonInterpreter at exit. Python's own allocator noise is not counted."""
    done = subprocess.run(["valgrind", "--error-exitcode=0", sys.executable, "-c",
                           RESET_AND_STEP, str(fmu_dir), "0"], env=python_env(
                               PYTHONMALLOC="malloc"),
                          capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "done" in done.stdout
    log = done.stderr
    assert "ERROR SUMMARY" in log
    for frame in ("finalizePythonInterpreter", "onLibraryUnload", "status_shim"):
        assert frame not in log, log[log.index(frame) - 2000:log.index(frame) + 500]


# --- no C compiler ---------------------------------------------------------------------------

def no_compiler_env(tmp_path):
    """An environment whose PATH has python and nothing else (no cc, gcc, $CC)."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "python").symlink_to(sys.executable)
    env = python_env(PATH=str(bin_dir), XDG_CACHE_HOME=str(tmp_path / "cache"))
    env.pop("CC", None)
    return env


BAD_PARAMETER = textwrap.dedent("""
    import shutil, sys
    from fmpy.fmi1 import FMICallException
    from piezofmu.cosim.instance import FmuInstance, FmuError
    assert shutil.which("cc") is None and shutil.which("gcc") is None
    try:
        FmuInstance(sys.argv[1] + "/DrivingBeam.fmu", parameters=dict(stiffness=0.0))
    except FmuError as error:
        print(error.call, error.__context__.status, error.messages[-1])
""")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the shim is Linux only")
def test_build_without_a_c_compiler_keeps_fmi2error(tmp_path):
    env = no_compiler_env(tmp_path)
    out = tmp_path / "fmus"
    done = subprocess.run([sys.executable, str(ROOT / "build_fmu.py"), "--out", str(out)],
                          env=env, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    with zipfile.ZipFile(out / "DrivingBeam.fmu") as archive:
        assert archive.read("binaries/linux64/DrivingBeam.so") == \
            build.PREBUILT_SHIM.read_bytes()
    done = run_python(BAD_PARAMETER, out, env=env)
    assert done.returncode == 0, done.stderr
    call, status, message = done.stdout.strip().split(" ", 2)
    assert (call, int(status)) == ("exitInitializationMode", FMI2_ERROR)
    assert "stiffness must be > 0" in message


def test_changed_shim_source_without_a_compiler_is_one_clear_line(tmp_path):
    copy = tmp_path / "repo"
    shutil.copytree(ROOT / "piezofmu", copy / "piezofmu",
                    ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "fmu_sources", copy / "fmu_sources")
    shutil.copy(ROOT / "build_fmu.py", copy)
    shim = copy / "fmu_sources" / "shim" / "status_shim.c"
    shim.write_text(shim.read_text() + "\n/* changed */\n")
    env = no_compiler_env(tmp_path)
    env["PYTHONPATH"] = str(copy)
    done = subprocess.run([sys.executable, "-m", "piezofmu", "build", "--out",
                           str(tmp_path / "out")], env=env, capture_output=True, text=True,
                          timeout=300, cwd=copy)
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("piezofmu: run failed:"), done.stderr
    assert "no C compiler was found" in lines[0] and "--refresh-shim" in lines[0]


def test_shipped_shim_is_built_from_the_current_source():
    assert build.shim_marker() in build.PREBUILT_SHIM.read_bytes()


@pytest.mark.skipif(not shutil.which("cc"), reason="needs a C compiler to rebuild the shim")
def test_shipped_shim_is_what_the_source_compiles_to(tmp_path):
    assert build.compile_shim(tmp_path / "shim.so").read_bytes() == \
        build.PREBUILT_SHIM.read_bytes()


# --- sys.path ------------------------------------------------------------------------------
def test_instantiations_add_at_most_one_sys_path_entry_per_fmu_folder(fmu_dir):
    """pythonfmu adds the resources folder to sys.path at every instantiation; 20
    instances of each of two FMUs leave one entry per folder."""
    before = list(sys.path)
    for _ in range(20):
        for name in ("DrivingBeam", "ImpactController"):
            FmuInstance(fmu_dir / f"{name}.fmu").close()
    assert len(sys.path) - len(before) <= 2
