"""The runnable examples under examples/ run as documented and give the right numbers.

* libcosim_host.py: the SSP archive and the FMUs added one by one are the same system in
  libcosim (the same harvested energy), and its compliant contact comes close to the
  event-exact orchestrator;
* own_master.py: a forty-line fmpy master with the public contact helper finds the first
  impact where the analytic gap function of the free driving beam closes, and the later
  impacts where ``piezofmu.simulate`` finds them;
* test_fmu_step_response.py: the pytest example passes under pytest.
"""
import importlib.util
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

import piezofmu

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
BOUNCE = EXAMPLES / "model1_bounce.toml"


def run_example(args, cwd, fmu_dir, timeout=600):
    env = dict(os.environ, PIEZOFMU_FMU_DIR=str(fmu_dir))
    return subprocess.run([sys.executable, *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def load_example(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_libcosim_host_example(tmp_path, fmu_dir):
    stop = 0.2      # three impacts of model I
    done = run_example([EXAMPLES / "libcosim_host.py", BOUNCE, "--stop", stop,
                        "--out", tmp_path / "out"], tmp_path, fmu_dir)
    assert done.returncode == 0, done.stderr
    energy = {m.group(1).strip(): float(m.group(2)) for m in
              re.finditer(r"^(.+?)\s+energy (\S+) J, average power", done.stdout, re.M)}
    assert set(energy) == {"libcosim, from the SSP archive", "libcosim, FMUs one by one",
                           "orchestrator (exact impacts)"}, done.stdout
    assert energy["libcosim, FMUs one by one"] == pytest.approx(
        energy["libcosim, from the SSP archive"], rel=1e-12)
    exact = piezofmu.simulate(piezofmu.load_config(BOUNCE, {"simulation.stop_time_s": stop}),
                              fmu_dir=fmu_dir, progress=False).summary["energy_j"]
    assert energy["orchestrator (exact impacts)"] == pytest.approx(exact, rel=1e-6)
    # k_c = 1e6 N/m^1.5: the compliant contact's power within 1 % (-0.4 % over 0.3 s)
    assert energy["libcosim, from the SSP archive"] == pytest.approx(exact, rel=1e-2)
    assert (tmp_path / "out" / "harvester.ssp").is_file()


def first_contact_of_free_driving_beam(config) -> float:
    """First time (s) the gap g = 0 - z_d(t) + gap_m closes, the bimorph at rest and the
    driving beam's tip z_d from rest under base motion Q sin(w t) (closed form)."""
    d, exc = config["driving_beam"], config["excitation"]
    m, k, zeta = d["mass_kg"], d["stiffness_n_per_m"], d["damping_ratio"]
    q, w = exc["amplitude_m"], 2 * math.pi * exc["frequency_hz"]
    c, wn = 2 * zeta * math.sqrt(k * m), math.sqrt(k / m)
    h = (k + 1j * c * w) / (k - m * w**2 + 1j * c * w)      # tip over base, steady state
    a, wd = zeta * wn, wn * math.sqrt(1 - zeta**2)
    z_h0, zd_h0 = -q * h.imag, -q * w * h.real              # cancels the particular one
    b = (zd_h0 + a * z_h0) / wd

    def gap(t):
        z = q * (h * np.exp(1j * w * t)).imag + np.exp(-a * t) * (z_h0 * np.cos(wd * t)
                                                                  + b * np.sin(wd * t))
        return -z + config["contact"]["gap_m"]

    t = np.linspace(0.0, 1.0 / exc["frequency_hz"], 20001)
    first = int(np.argmax(gap(t) < 0.0))
    assert first > 0
    return brentq(gap, t[first - 1], t[first], xtol=1e-15)


def test_own_master_example(tmp_path, fmu_dir):
    stop = 0.3
    config = piezofmu.load_config(BOUNCE, {"simulation.stop_time_s": stop})
    impacts, energy = load_example("own_master").run(config, fmu_dir, stop)
    # both locate the impact to 1e-12 s
    assert abs(impacts[0][0] - first_contact_of_free_driving_beam(config)) < 2e-12
    reference = piezofmu.simulate(config, fmu_dir=fmu_dir, progress=False)
    assert reference.summary["statistics"]["events"]["stick"] == 0
    assert len(impacts) == len(reference.impacts) == 4
    for (t, outcome), expected in zip(impacts, reference.impacts):
        assert t == pytest.approx(expected["t"], abs=3e-12)
        assert outcome.impulse == pytest.approx(expected["impulse"], rel=1e-7)
        # Newton's law at the impact: the relative velocity reverses with factor e
        assert outcome.vd_after - outcome.vp_after == pytest.approx(
            -0.6 * (outcome.vd_before - outcome.vp_before), rel=1e-12)
    assert energy == pytest.approx(reference.summary["energy_j"], rel=1e-9)

    # steps five times longer: the FMUs step exactly, so the same impact times to 1e-11 s
    done = run_example([EXAMPLES / "own_master.py", "--stop", 0.06, "--step", 5e-4,
                        "--out", tmp_path / "o"], tmp_path, fmu_dir)
    assert done.returncode == 0, done.stderr
    assert "2 impacts in 0.06 s" in done.stdout
    printed = [float(line.split()[0]) for line in done.stdout.splitlines()[1:3]]
    assert printed == pytest.approx([t for t, _ in impacts[:2]], abs=1e-11)
    refused = run_example([EXAMPLES / "own_master.py", EXAMPLES / "model2_light_bimorph.toml",
                           "--out", tmp_path / "o"], tmp_path, fmu_dir)
    assert refused.returncode == 1
    assert refused.stderr.strip() == ("own_master.py: error: contact.mode must be 'bounce' "
                                      "(this master has no controller gate and no pluck)")


def test_fmu_unit_test_example(tmp_path, fmu_dir):
    done = run_example(["-m", "pytest", "-q", "-p", "no:cacheprovider",
                        EXAMPLES / "test_fmu_step_response.py"], tmp_path, fmu_dir)
    assert done.returncode == 0, done.stdout + done.stderr
    assert re.search(r"\b2 passed\b", done.stdout), done.stdout
