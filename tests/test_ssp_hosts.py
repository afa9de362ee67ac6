"""The SSP export in three hosts: libcosim (libcosimpy), Ecos (ecospy) and fmpy.ssp.

Each host runs the same archive of examples/model1_bounce.toml (k_c = 1e6 N/m^1.5, 20 us,
0.3 s, the first row of the table in docs/fmu_hosts.md) in its own process, which must
exit 0. All three use a fixed-step Jacobi master, so their runs agree with libcosim's to
rounding, and with the orchestrator within the error that table measured for this k_c.
"""
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from piezofmu.packaging.ssp import PARAMETER_SET, export_ssp, fmpy_parameter_set
from piezofmu.run.config import load_config
from piezofmu.run.simulation import simulate

ROOT = Path(__file__).resolve().parent.parent
BOUNCE = ROOT / "examples" / "model1_bounce.toml"
STOP, K, H = 0.3, 1.0e6, 2.0e-5

HOSTS = {
    "fmpy.ssp": """
        from fmpy.ssp.simulation import simulate_ssp
        from piezofmu.packaging.ssp import fmpy_parameter_set
        res = simulate_ssp(path, stop_time=stop, step_size=h,
                           parameter_set=fmpy_parameter_set(path))
        # outputs are recorded after the step from res["time"]
        out = dict(t=list(res["time"] + h), zd=list(res["driving.z"]),
                   zp=list(res["piezo.z"]), energy=float(res["piezo.energy"][-1]),
                   mass=float("nan"))
    """,
    "ecos": """
        from ecospy import EcosSimulation
        from ecospy.lib import EcosLib
        EcosLib.set_log_level("warn")
        sim = EcosSimulation(step_size=h, ssp_path=path)
        sim.init(parameter_set=sys.argv[4])
        out = dict(t=[], zd=[], zp=[])
        for _ in range(int(round(stop / h))):
            sim.step()
            out["t"].append(sim.get_time())
            out["zd"].append(sim.get_real("driving::z"))
            out["zp"].append(sim.get_real("piezo::z"))
        out.update(energy=sim.get_real("piezo::energy"), mass=sim.get_real("piezo::mass"))
        sim.terminate()
        sim.free()
    """,
}
RUNNER = """
    import json, sys
    import piezofmu
    path, stop, h = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
{body}
    print(json.dumps(out))
"""


def _ecos_loads() -> str:
    """Why ecospy cannot load here ('' if it can): its library needs libtbb.so.12."""
    try:
        import ecospy  # noqa: F401
    except OSError as error:
        return f"ecospy cannot load its library ({error}): apt-get install libtbb12"
    return ""


def run_host(host: str, path: Path) -> dict:
    if host == "ecos" and _ecos_loads():
        pytest.skip(_ecos_loads())
    script = textwrap.dedent(RUNNER.format(body=textwrap.indent(textwrap.dedent(
        HOSTS[host]), "    ")))
    done = subprocess.run([sys.executable, "-c", script, str(path), repr(STOP), repr(H),
                           PARAMETER_SET], capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), cwd=ROOT)
    assert done.returncode == 0, (host, done.returncode, done.stderr[-3000:])
    return json.loads(done.stdout.strip().splitlines()[-1])


def onsets(t, d):
    i = np.nonzero((d[:-1] <= 0.0) & (d[1:] > 0.0))[0]
    return t[i] + (t[i + 1] - t[i]) * (-d[i]) / (d[i + 1] - d[i])


@pytest.fixture(scope="module")
def archive(fmu_dir, tmp_path_factory):
    config = load_config(BOUNCE, {"simulation.stop_time_s": STOP})
    path = export_ssp(config, tmp_path_factory.mktemp("ssp") / "bounce.ssp", fmu_dir=fmu_dir,
                      contact_stiffness=K, step_size=H)
    return config, path


@pytest.fixture(scope="module")
def libcosim(archive):
    from test_ssp import libcosim_run
    config, path = archive
    t, samples, last = libcosim_run(path, STOP, H, series_of=[("driving", "z"), ("piezo", "z")],
                                    last_of=[("piezo", "energy"), ("piezo", "mass")])
    return dict(t=t, zd=samples[("driving", "z")], zp=samples[("piezo", "z")],
                energy=last[("piezo", "energy")], mass=last[("piezo", "mass")])


@pytest.mark.parametrize("host", list(HOSTS))
def test_host_runs_the_archive_like_libcosim_and_the_orchestrator(fmu_dir, archive,
                                                                 libcosim, host):
    config, path = archive
    got = run_host(host, path)
    t = np.array(got["t"])
    n = int(round(STOP / H))
    assert len(t) == n and t[-1] == pytest.approx(STOP, abs=1e-12)
    np.testing.assert_allclose(t, libcosim["t"], rtol=0, atol=1e-12)
    scale = np.max(np.abs(libcosim["zd"]))
    for key in ("zd", "zp"):
        np.testing.assert_allclose(got[key], libcosim[key], rtol=0, atol=1e-9 * scale)
    assert got["energy"] == pytest.approx(libcosim["energy"], rel=1e-9)
    if host == "ecos":         # the parameter set reached the FMUs (not their defaults)
        assert got["mass"] == libcosim["mass"]

    reference = simulate(config, fmu_dir=fmu_dir)
    t_ref = np.array([impact["t"] for impact in reference.impacts])
    gap = config["contact"]["gap_m"]
    d = np.array(got["zd"]) - np.array(got["zp"]) - gap
    t_on = onsets(np.concatenate([[0.0], t]), np.concatenate([[-gap], d]))
    assert len(t_on) == len(t_ref) == 4
    assert abs(t_on[0] - t_ref[0]) < 1e-7          # before any contact: onset detection
    assert np.max(np.abs(t_on - t_ref)) < 1.0e-3   # table, k_c = 1e6: 7.5e-4 s
    power, p_ref = got["energy"] / STOP, reference.summary["average_power_w"]
    assert abs(power - p_ref) / p_ref < 0.006      # table, k_c = 1e6: -0.40 %


def test_fmpy_parameter_set_gives_the_geometry_as_lumped_values(archive):
    config, path = archive
    params = {p.name: p.value for p in fmpy_parameter_set(path).parameters}
    assert "piezo.parameters_from" not in params and "piezo.length" in params
    from piezofmu.run.wiring import build_models
    model = build_models(config)["piezo"].model
    assert params["piezo.mass"] == model.mass_q and params["piezo.stiffness"] == \
        model.stiffness_q
    assert params["piezo.coupling"] == model.electrical.theta
    assert params["piezo.capacitance"] == model.electrical.capacitance
    assert params["driving.mass"] == config["driving_beam"]["mass_kg"]
    assert params["contact.stiffness"] == K


@pytest.mark.parametrize("example, overrides, named", [
    ("model1_bounce.toml", {"driving_beam.model": "euler_bernoulli"},
     r"driving\.model = 'euler_bernoulli'"),
    ("model1_chirp.toml", {}, r"excitation\.kind = 'chirp'")])
def test_fmpy_parameter_set_refuses_a_string_it_cannot_set(fmu_dir, tmp_path, example,
                                                          overrides, named):
    config = load_config(ROOT / "examples" / example, overrides)
    path = export_ssp(config, tmp_path / "s.ssp", fmu_dir=fmu_dir, step_size=H)
    with pytest.raises(ValueError, match=named):
        fmpy_parameter_set(path)


def test_unconnected_inputs_are_not_declared(archive):
    """fmpy.ssp's reader wires a declared input without a connection to the previous
    input's source; the export declares only connected inputs (impulse never is)."""
    import zipfile
    _, path = archive
    text = zipfile.ZipFile(path).read("SystemStructure.ssd").decode()
    assert 'name="impulse"' not in text
    assert 'name="engaged" kind="input"' not in text     # bounce mode: no gate
    assert f'name="{PARAMETER_SET}"' in text
