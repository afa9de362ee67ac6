"""examples/harvester_walkthrough.ipynb runs from top to bottom (nbclient), in a kernel
launched from this test's own Python, and what it prints is the physics it claims.

The kernel spec is written into a temporary JUPYTER_PATH, so the test needs no kernel
installed on the machine and never picks up another Python's ``python3`` kernel.
"""
import json
import re
import sys
from pathlib import Path

import nbclient
import nbformat
import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
NOTEBOOK = EXAMPLES / "harvester_walkthrough.ipynb"
KERNEL = "piezofmu-test"


@pytest.fixture
def kernel_from_this_python(tmp_path, monkeypatch, fmu_dir):
    spec = tmp_path / "jupyter" / "kernels" / KERNEL
    spec.mkdir(parents=True)
    (spec / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "piezofmu test", "language": "python"}))
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "jupyter"))
    monkeypatch.setenv("JUPYTER_RUNTIME_DIR", str(tmp_path / "runtime"))
    monkeypatch.setenv("IPYTHONDIR", str(tmp_path / "ipython"))
    monkeypatch.setenv("PIEZOFMU_FMU_DIR", str(fmu_dir))   # the session's FMUs
    monkeypatch.delenv("MPLBACKEND", raising=False)          # the kernel's inline backend
    return KERNEL


def text_of(cell) -> str:
    return "".join(o.get("text", "") if o["output_type"] == "stream" else
                   o.get("data", {}).get("text/plain", "") for o in cell.get("outputs", []))


def test_notebook_runs_and_shows_the_physics(kernel_from_this_python):
    nb = nbformat.read(NOTEBOOK, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), \
        "commit the notebook without outputs"
    client = nbclient.NotebookClient(nb, kernel_name=kernel_from_this_python, timeout=600,
                                     resources={"metadata": {"path": str(EXAMPLES)}})
    client.execute()
    errors = [o for c in nb.cells for o in c.get("outputs", []) if o["output_type"] == "error"]
    assert errors == []
    printed = "\n".join(text_of(c) for c in nb.cells if c.cell_type == "code")
    images = sum("image/png" in o.get("data", {}) for c in nb.cells for o in c.get("outputs", []))
    assert images == 2                      # the time series and the power curves, inline

    # the simulation settles on the orbit Newton finds: same phase, speed and power
    sim = re.search(r"simulation, last impact: phase (\S+), approach (\S+) m/s", printed)
    orb = re.search(r"orbit:\s+phase (\S+), approach (\S+) m/s", printed)
    assert abs(float(sim.group(1)) - float(orb.group(1))) < 1e-4
    assert float(sim.group(2)) == pytest.approx(float(orb.group(2)), rel=1e-3)
    power = re.search(r"power: orbit (\S+) W, simulation's second half (\S+) W", printed)
    assert float(power.group(2)) == pytest.approx(float(power.group(1)), rel=1e-2)
    assert "largest |lambda| = " in printed and ": stable" in printed
    # impact-driven beats the directly excited bimorph (on 33 kOhm, Erturk-Inman-corrected
    # forcing) by more than two orders of magnitude (README, claim 1c: 734x)
    ratio = re.search(r"ratio (\S+)$", printed, re.M)
    assert 1e2 < float(ratio.group(1)) < 1e4
