"""A unit test of one FMU with fmpy and pytest: the DrivingBeam's step response.

With a fixed base (``base_excited = false``) and a constant tip force F0 (the input
``f_contact``, held from t = 0), the lumped beam m z'' + c z' + k z = F0 starting at rest
answers with the closed form

    z(t) = F0/k [1 - exp(-zeta w t) (cos(w_d t) + zeta / sqrt(1 - zeta^2) sin(w_d t))],

w = sqrt(k/m), w_d = w sqrt(1 - zeta^2). The FMU steps exactly (matrix exponential), so it
matches to rounding at any output step; and its energy ledger closes: the work of the
force, F0 z(t), is the energy stored plus the energy dissipated.

    python -m pytest examples/test_fmu_step_response.py
"""
import math

import numpy as np
import pytest
from fmpy import simulate_fmu

import piezofmu

M, K, ZETA, F0 = 1.0e-3, 10.0, 0.05, 2.0e-3      # kg, N/m, 1, N


@pytest.fixture(scope="module")
def driving_beam_fmu(tmp_path_factory):
    """DrivingBeam.fmu, built for this test module."""
    paths = piezofmu.build_fmus(tmp_path_factory.mktemp("fmus"))
    return next(p for p in paths if p.name == "DrivingBeam.fmu")


def closed_form(t):
    w = math.sqrt(K / M)
    wd = w * math.sqrt(1.0 - ZETA**2)
    decay = np.exp(-ZETA * w * t)
    return F0 / K * (1.0 - decay * (np.cos(wd * t) + ZETA / math.sqrt(1 - ZETA**2)
                                    * np.sin(wd * t)))


@pytest.fixture(scope="module")
def response(driving_beam_fmu):
    period = 2 * math.pi / math.sqrt(K / M)
    return simulate_fmu(str(driving_beam_fmu), stop_time=5 * period,
                        output_interval=period / 50,
                        start_values={"mass": M, "stiffness": K, "damping_ratio": ZETA,
                                      "base_excited": False, "f_contact": F0},
                        output=["z", "zdot", "energy_stored", "energy_dissipated",
                                "work_contact"])


def test_step_response_is_the_closed_form(response):
    t, z = response["time"], response["z"]
    assert len(t) == 251
    # overshoot to nearly twice the static deflection F0/k = 0.2 mm: a real oscillation
    assert z.max() > 1.8 * F0 / K
    np.testing.assert_allclose(z, closed_form(t), rtol=0, atol=1e-12 * F0 / K)


def test_energy_ledger_closes(response):
    work = F0 * response["z"]           # a constant force: its work is F0 times the travel
    np.testing.assert_allclose(response["work_contact"], work, rtol=1e-9, atol=1e-15)
    stored_and_lost = response["energy_stored"] + response["energy_dissipated"]
    np.testing.assert_allclose(stored_and_lost, work, rtol=1e-9, atol=1e-15)
