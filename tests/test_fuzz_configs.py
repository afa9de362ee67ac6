"""The hypothesis fuzz over the config schema (tests/fuzz_configs.py), in a fresh process
with a time limit: a run that spins fails here, naming its config, and the suite goes on."""
import json
import subprocess
import sys
from pathlib import Path

FUZZ = Path(__file__).resolve().parent / "fuzz_configs.py"
#: s: the 25 examples take about 10 s alone and 60 s on a loaded machine
TIME_LIMIT = 400


def test_no_silent_wrong_numbers(fmu_dir, tmp_path):
    try:
        run = subprocess.run([sys.executable, str(FUZZ), str(fmu_dir), str(tmp_path)],
                             capture_output=True, text=True, timeout=TIME_LIMIT)
    except subprocess.TimeoutExpired:
        last = json.loads((tmp_path / "last_config.json").read_text())
        raise AssertionError(f"a fuzzed run took over {TIME_LIMIT} s: {last}") from None
    assert run.returncode == 0, run.stdout[-5000:] + run.stderr[-5000:]
    assert "fuzz: all examples passed" in run.stdout
