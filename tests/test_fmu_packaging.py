"""Packaging of the three FMUs: valid and deterministic archives, self-contained code, and
the hosts they run in (fmpy, libcosim, a plain C host), including the fmi2Error shim.

The FMUs are built once per session (``fmu_dir`` in conftest.py). pythonfmu's library must
never be unloaded and re-loaded in one process: the instances here are FmuInstance objects
(which only call fmi2FreeInstance). ``fmpy.simulate_fmu`` does unload the FMU's binary, but
on Linux that binary is the status shim, which never unloads pythonfmu's library.
"""
import gc
import json
import math
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import textwrap
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from piezofmu.cosim.instance import FmuError
from piezofmu.fmi.variables import FMUS, UNITS
from piezofmu.packaging.build import build_all, slave_module_name
from piezofmu.physics import SliderCrank

ROOT = Path(__file__).resolve().parent.parent
NAMES = list(FMUS)
FMI2_ERROR = 3              # fmi2Error (fmi2Fatal, 4, is what pythonfmu gives for exceptions)
Q, F = 1.0e-3, 12.5          # base amplitude (m) and frequency (Hz) used below
H = 1.0e-3                   # communication step (s)


def bundled_package(fmu: Path) -> str:
    """Name of the ``_piezofmu_<hash>`` package inside an FMU."""
    with zipfile.ZipFile(fmu) as archive:
        names = {m.group(1) for n in archive.namelist()
                 if (m := re.match(r"resources/(_piezofmu_[0-9a-f]+)/__init__\.py$", n))}
    assert len(names) == 1, names
    return names.pop()


def base_motion(t):
    return Q * np.sin(2.0 * np.pi * F * np.asarray(t))


# --- the archive -------------------------------------------------------------------------

@pytest.mark.parametrize("name", NAMES)
def test_model_description(fmu_dir, name):
    fmu = fmu_dir / f"{name}.fmu"
    assert validate_fmu(str(fmu)) == []

    md = read_model_description(str(fmu))
    found = {v.name: v for v in md.modelVariables}
    declared = FMUS[name]
    assert list(found) == [v.name for v in declared]
    assert found["error_flag"].valueReference == 0 and found["error_flag"].type == "Boolean"
    with_unit = [v for v in declared if v.kind == "Real" and v.unit]
    assert with_unit
    for var in with_unit:
        assert found[var.name].unit == var.unit, var.name

    defined = {unit.name: unit for unit in md.unitDefinitions}
    assert {v.unit for v in with_unit} <= set(defined)
    for unit_name, unit in defined.items():
        if UNITS[unit_name] is None:           # N/m^n: no integer base-unit exponents
            assert unit.baseUnit is None, unit_name
            continue
        exponents = {k: getattr(unit.baseUnit, k) for k in UNITS[unit_name]}
        assert exponents == UNITS[unit_name], unit_name
    for var in declared:                       # the exact bounds (tests/test_conformance.py)
        assert found[var.name].min == (None if var.min is None else repr(float(var.min)))
        assert found[var.name].max == (None if var.max is None else repr(float(var.max)))
    # the declared start values, which a host applies (they were 0 and "": a host that set
    # them got "mass must be > 0" at initialization)
    for var in declared:
        if var.start is not None and found[var.name].start is not None:
            start = found[var.name].start
            expected = {"Real": lambda v: float(v), "Boolean": lambda v: v in ("true", "1"),
                        "String": str}[var.kind](start)
            # pythonfmu writes a Real's start with 16 significant digits
            assert expected == (pytest.approx(var.start, rel=1e-15) if var.kind == "Real"
                                else var.start), (var.name, start, var.start)
    assert all(found[v.name].start is not None for v in declared
               if v.causality == "parameter")

    root = ET.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    assert root.find("ModelStructure/InitialUnknowns") is not None
    outputs = {v.name for v in declared if v.causality == "output"}
    assert {u.variable.name for u in md.initialUnknowns} == outputs
    assert {u.variable.name for u in md.outputs} == outputs

    assert md.coSimulation.canGetAndSetFMUstate is True
    assert md.coSimulation.canSerializeFMUstate is True
    # FMI Library hosts (PyFMI) refuse an FMU that needs an execution tool; this one holds
    # its code and needs a Python in the host's process (resources/requirements.txt)
    assert md.coSimulation.needsExecutionTool is False
    co_simulation = root.find("CoSimulation")
    assert co_simulation.get("needsExecutionTool") == "false"


def test_initial_unknowns_name_their_dependencies(fmu_dir):
    md = read_model_description(str(fmu_dir / "PiezoBimorph.fmu"))
    initial = {u.variable.name: u for u in md.initialUnknowns}
    assert [v.name for v in initial["z"].dependencies] == ["z_start"]
    assert [v.name for v in initial["voltage"].dependencies] == ["voltage_start"]
    assert {v.name for v in initial["power"].dependencies} == {"voltage_start", "resistance"}
    assert initial["energy"].dependencies == []
    root = ET.fromstring(zipfile.ZipFile(fmu_dir / "PiezoBimorph.fmu").read(
        "modelDescription.xml"))
    index = {u.get("index"): u for u in root.iter("Unknown")
             if u in root.find("ModelStructure/InitialUnknowns")}
    by_name = {v.name: str(i) for i, v in enumerate(md.modelVariables, start=1)}
    # m_eff depends on every structural parameter: no dependencies attribute (= all)
    assert "dependencies" not in index[by_name["m_eff"]].attrib
    controller = read_model_description(str(fmu_dir / "ImpactController.fmu"))
    outputs = {u.variable.name: u for u in controller.outputs}
    assert [v.name for v in outputs["x"].dependencies] == ["z_base"]
    x = [u for u in ET.fromstring(zipfile.ZipFile(fmu_dir / "ImpactController.fmu").read(
        "modelDescription.xml")).find("ModelStructure/InitialUnknowns")]
    assert all("dependencies" not in u.attrib for u in x)   # x(z_base, geometry): all


def test_rebuild_is_byte_identical(fmu_dir, tmp_path):
    first = build_all(tmp_path / "first")
    again = build_all(tmp_path / "again")
    assert [p.name for p in again] == [f"{n}.fmu" for n in NAMES]
    for one, other in zip(first, again):
        assert one.read_bytes() == other.read_bytes(), one.name
    # and the session's build, unless the sources were edited since (new bundle hash)
    if bundled_package(fmu_dir / "DrivingBeam.fmu") == bundled_package(again[0]):
        for path in again:
            assert path.read_bytes() == (fmu_dir / path.name).read_bytes(), path.name


@pytest.mark.parametrize("name", NAMES)
def test_requirements_name_numpy_and_scipy(fmu_dir, name):
    with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as archive:
        text = archive.read("resources/requirements.txt").decode()
    packages = {re.match(r"[A-Za-z0-9_.\-]+", line.strip()).group(0).lower()
                for line in text.splitlines() if line.strip() and not line.startswith("#")}
    assert {"numpy", "scipy"} <= packages


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the shim is Linux only")
@pytest.mark.parametrize("name", NAMES)
def test_linux_binary_is_the_status_shim(fmu_dir, name):
    with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as archive:
        shim = archive.read(f"binaries/linux64/{name}.so")
        inner = archive.read("binaries/linux64/pythonfmu-export.so")
    import pythonfmu
    original = (Path(pythonfmu.__file__).parent
                / "resources/binaries/linux64/libpythonfmu-export.so").read_bytes()
    assert inner == original
    assert shim != original and b"pythonfmu-export.so" in shim


# --- fmpy --------------------------------------------------------------------------------

SIMULATE_START = {
    "DrivingBeam": {"base_amplitude": Q, "base_frequency": F},
    "PiezoBimorph": {"base_amplitude": Q, "base_frequency": F, "base_excited": True},
    "ImpactController": {"z_base": 0.8e-3},
    # the lower tip raised 1.2 mm: 0.2 mm into the upper one, which rests 1 mm above it
    "ContactForce": {"z_lower": 1.2e-3},
    "BaseExcitation": {"kind": "sine", "amplitude": Q, "frequency": F},
}


@pytest.mark.parametrize("name", NAMES)
def test_simulate_fmu(fmu_dir, name):
    result = fmpy.simulate_fmu(str(fmu_dir / f"{name}.fmu"), start_values=SIMULATE_START[name],
                               stop_time=0.1, output_interval=H)
    t = result["time"]
    assert len(t) == 101 and t[-1] == pytest.approx(0.1)
    if name == "ImpactController":
        expected = SliderCrank().offset(0.8e-3)
        assert expected > 0.0
        np.testing.assert_allclose(result["x"], expected, rtol=1e-14)
        return
    if name == "ContactForce":
        np.testing.assert_allclose(result["penetration"], 0.2e-3, rtol=1e-12)
        assert np.all(result["f_upper"] > 0.0)
        np.testing.assert_allclose(result["f_lower"], -result["f_upper"], rtol=1e-15)
        return
    if name == "BaseExcitation":     # the internal sine of the beams, and its acceleration
        np.testing.assert_allclose(result["z_base"], base_motion(t), rtol=0, atol=1e-15)
        np.testing.assert_allclose(result["a_base"], -(2 * np.pi * F) ** 2 * base_motion(t),
                                   rtol=0, atol=1e-12)
        return
    z = result["z"]
    assert np.all(np.isfinite(z)) and np.max(np.abs(z)) > 1e-5
    np.testing.assert_allclose(result["z_base"], base_motion(t), rtol=0, atol=1e-12)
    if name == "PiezoBimorph":
        assert np.all(np.isfinite(result["voltage"])) and np.max(np.abs(result["voltage"])) > 0


def test_three_fmus_in_one_process_run_their_own_code(fmu_dir):
    """A fresh Python process (nothing built or imported in it before) that imports the
    repository's piezofmu and then loads all three FMUs."""
    modules = {n: slave_module_name(n) for n in ("DrivingBeam", "PiezoBimorph",
                                                   "ImpactController")}
    script = textwrap.dedent(f"""
        import json, sys
        import piezofmu.physics
        from piezofmu.cosim.instance import FmuInstance
        d = sys.argv[1]
        beam = FmuInstance(d + "/DrivingBeam.fmu",
                           parameters=dict(base_amplitude={Q!r}, base_frequency={F!r}))
        piezo = FmuInstance(d + "/PiezoBimorph.fmu",
                            parameters=dict(base_amplitude={Q!r}, base_frequency={F!r},
                                            base_excited=True))
        ctrl = FmuInstance(d + "/ImpactController.fmu")
        for _ in range(20):
            beam.step({H!r}); piezo.step({H!r})
            ctrl.set(z_base=beam.get("z_base")); ctrl.step({H!r})
        out = dict(
            piezofmu=piezofmu.__file__,
            bundled={{k: m.__file__ for k, m in sys.modules.items()
                      if k.startswith("_piezofmu_") and "." not in k}},
            slaves={{n: sys.modules[m].__file__ for n, m in {modules!r}.items()}},
            beam_base=sys.modules[{modules["DrivingBeam"]!r}].DrivingBeam.__mro__[1].__module__,
            unzipped={{i.name: i.fmu.unzipDirectory for i in (beam, piezo, ctrl)}},
            variables={{i.name: list(i.variables) for i in (beam, piezo, ctrl)}},
            names=[beam.name, piezo.name, ctrl.name],
            z=beam.get("z"), voltage=piezo.get("voltage"),
            ctrl_z_base=ctrl.get("z_base"), x=ctrl.get("x"))
        for i in (beam, piezo, ctrl):
            i.close()
        print(json.dumps(out, default=str))
    """)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, "-c", script, str(fmu_dir)], env=env,
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    beam, piezo, ctrl = out["names"]

    assert Path(out["piezofmu"]).resolve() == ROOT / "piezofmu" / "__init__.py"
    package = bundled_package(fmu_dir / "DrivingBeam.fmu")
    assert list(out["bundled"]) == [package]
    resources = [Path(u).resolve() / "resources" for u in out["unzipped"].values()]
    bundled_file = Path(out["bundled"][package]).resolve()
    assert bundled_file.parent.parent in resources
    assert not bundled_file.is_relative_to(ROOT)
    for name, file in out["slaves"].items():
        assert Path(file).resolve().parent in resources, name
    assert out["beam_base"] == f"{package}.fmi.beam_slave"

    assert "voltage" not in out["variables"][beam]
    assert "voltage" in out["variables"][piezo]
    assert set(out["variables"][ctrl]) == {v.name for v in FMUS["ImpactController"]}
    assert math.isfinite(out["z"]) and out["z"] != 0.0
    assert math.isfinite(out["voltage"]) and out["voltage"] != 0.0
    assert out["ctrl_z_base"] == pytest.approx(float(base_motion(20 * H)), abs=1e-15)
    assert out["x"] == pytest.approx(SliderCrank().offset(out["ctrl_z_base"]), rel=1e-14,
                                     abs=1e-18)


def test_two_instances_of_one_fmu_are_independent(instantiate):
    excitation = dict(base_amplitude=Q, base_frequency=F)
    a = instantiate("DrivingBeam", mass=1.0e-3, **excitation)
    b = instantiate("DrivingBeam", mass=2.0e-3, **excitation)
    za, zb = [], []
    for _ in range(30):
        a.step(H)
        b.step(H)
        za.append(a.get("z"))
        zb.append(b.get("z"))
    assert np.max(np.abs(np.subtract(za, zb))) > 1e-5
    assert a.get("m_eff") != b.get("m_eff")

    # b alone (a fresh instance, never interleaved) follows exactly the same trajectory
    alone = instantiate("DrivingBeam", mass=2.0e-3, **excitation)
    z_alone = []
    for _ in range(30):
        alone.step(H)
        z_alone.append(alone.get("z"))
    assert z_alone == zb

    # stepping a does not move b
    before = b.get("z", "zdot", "energy_stored")
    for _ in range(10):
        a.step(H)
    assert b.get("z", "zdot", "energy_stored") == before


# --- libcosim ----------------------------------------------------------------------------

def test_libcosim_runs_the_three_fmus(fmu_dir, instantiate):
    """libcosimpy loads libcosim into this Python process: pythonfmu's library finds the
    interpreter's symbols there (libpython is loaded by the python executable), so nothing
    extra is needed here; a non-Python host needs libpython preloaded (see the C host test)."""
    libcosim = pytest.importorskip("libcosimpy.CosimExecution")
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    step_ns, stop_ns = int(round(H * 1e9)), 100_000_000
    n_steps = stop_ns // step_ns
    execution = libcosim.CosimExecution.from_step_size(step_ns)
    slaves, index = [], {}
    for name, instance in [("DrivingBeam", "beam"), ("PiezoBimorph", "piezo"),
                           ("ImpactController", "ctrl"), ("DrivingBeam", "beam2")]:
        slaves.append(CosimLocalSlave(fmu_path=str(fmu_dir / f"{name}.fmu"),
                                      instance_name=instance))
        index[instance] = execution.add_local_slave(slaves[-1])
        assert index[instance] >= 0, instance
    refs = {key: {v.name.decode(): v.reference for v in execution.slave_variables(i)}
            for key, i in index.items()}

    def vr(instance, variable):
        return refs[instance][variable]

    assert execution.connect_real_variables(index["beam"], vr("beam", "z_base"),
                                            index["ctrl"], vr("ctrl", "z_base")) == 0
    for instance, amplitude in (("beam", Q), ("beam2", 2 * Q)):
        assert execution.real_initial_value(index[instance], vr(instance, "base_amplitude"),
                                            amplitude)
        assert execution.real_initial_value(index[instance], vr(instance, "base_frequency"), F)
    series = CosimObserver.create_time_series()
    last = CosimObserver.create_last_value()
    assert execution.add_observer(series) and execution.add_observer(last)
    assert series.start_time_series(index["beam"], vr("beam", "z"), CosimVariableType.REAL)
    assert execution.simulate_until(stop_ns)
    assert execution.status().current_time == stop_ns

    # from_step=1: libcosimpy trims its sample arrays by counting step numbers equal to 0
    times, steps, z_cosim = series.time_series_real_samples(
        index["beam"], vr("beam", "z"), from_step=1, sample_count=n_steps)
    assert list(steps) == list(range(1, n_steps + 1))
    assert times[-1] == stop_ns
    (z_last,) = last.last_real_values(index["beam"], [vr("beam", "z")])
    (z_beam2,) = last.last_real_values(index["beam2"], [vr("beam2", "z")])
    x, ctrl_zb = last.last_real_values(index["ctrl"], [vr("ctrl", "x"), vr("ctrl", "z_base")])
    del series, last, execution, slaves      # free the instances here, not at exit
    gc.collect()

    reference = instantiate("DrivingBeam", base_amplitude=Q, base_frequency=F)
    z_ref = []
    for _ in range(n_steps):
        reference.step(H)
        z_ref.append(reference.get("z"))
    assert np.all(np.isfinite(z_cosim)) and abs(z_last) > 1e-5
    np.testing.assert_allclose(z_cosim, z_ref, rtol=1e-9, atol=1e-9 * np.max(np.abs(z_ref)))
    assert z_last == pytest.approx(z_ref[-1], rel=1e-9)
    assert z_beam2 == pytest.approx(2 * z_ref[-1], rel=1e-9)   # linear, independent instance
    # libcosim transfers connected values after each step: the controller has the beam's
    # base displacement of the previous communication point.
    assert ctrl_zb == pytest.approx(float(base_motion(0.1 - H)), abs=1e-15)
    assert x == pytest.approx(SliderCrank().offset(ctrl_zb), rel=1e-12) and x > 0


# --- bad input -> fmi2Error --------------------------------------------------------------

POSITIVE = "(0, inf)"
GEOMETRY = {"parameters_from": "geometry"}
BAD_INPUT = [
    ("DrivingBeam", {"mass": 0.0}, "mass", POSITIVE),
    ("DrivingBeam", {"mass": -1.0}, "mass", POSITIVE),
    ("DrivingBeam", {"stiffness": 0.0}, "stiffness", POSITIVE),
    ("DrivingBeam", {"stiffness": -10.0}, "stiffness", POSITIVE),
    ("DrivingBeam", {"damping_ratio": -0.1}, "damping_ratio", "[0, 1)"),
    ("DrivingBeam", {"damping_ratio": 1.0}, "damping_ratio", "[0, 1)"),
    ("DrivingBeam", {**GEOMETRY, "length": 0.0}, "length", POSITIVE),
    ("DrivingBeam", {**GEOMETRY, "width": -0.01}, "width", POSITIVE),
    ("DrivingBeam", {**GEOMETRY, "thickness": 0.0}, "thickness", POSITIVE),
    ("PiezoBimorph", {"resistance": 0.0}, "resistance", POSITIVE),
    ("PiezoBimorph", {"resistance": -1.0e5}, "resistance", POSITIVE),
    ("PiezoBimorph", {"capacitance": 0.0}, "capacitance", POSITIVE),
    ("PiezoBimorph", {**GEOMETRY, "piezo_thickness": 0.0}, "piezo_thickness", POSITIVE),
    ("PiezoBimorph", {**GEOMETRY, "substrate_thickness": -1e-4}, "substrate_thickness",
     POSITIVE),
    ("PiezoBimorph", {"model": "bogus"}, "model", "one of lumped, euler_bernoulli"),
    ("ImpactController", {"rod_length": 0.5e-3}, "rod_length",
     ">= crank_radius + |crank_offset| = 0.001"),
]


@pytest.mark.parametrize("name, parameters, parameter, allowed", BAD_INPUT,
                         ids=[f"{n}-{'-'.join(f'{k}={v}' for k, v in p.items())}"
                              for n, p, _, _ in BAD_INPUT])
def test_bad_parameter_is_fmi2error(instantiate, name, parameters, parameter, allowed):
    with pytest.raises(FmuError) as caught:
        instantiate(name, **parameters)
    error = caught.value
    assert error.call == "exitInitializationMode"
    message = " ".join(error.messages)
    assert re.search(rf"\b{re.escape(parameter)}\b", message), message
    assert allowed in message, message
    status = error.__context__           # the FMICallException FmuError was raised from
    assert isinstance(status, FMICallException)
    assert status.status == FMI2_ERROR, f"status {status.status}, not fmi2Error"


def test_failed_step_is_fmi2error(instantiate):
    beam = instantiate("DrivingBeam")
    with pytest.raises(FmuError, match="step size must be >= 0") as caught:
        beam.step(-H)
    assert caught.value.__context__.status == FMI2_ERROR


# --- a host that is not Python -----------------------------------------------------------

C_HOST = r"""
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
typedef struct {
    void (*logger)(void *, const char *, int, const char *, const char *, ...);
    void *(*allocate)(size_t, size_t); void (*free)(void *); void *stepFinished, *env;
} Callbacks;
static void logger(void *env, const char *name, int status, const char *category,
                   const char *message, ...) {
    va_list args; va_start(args, message);
    printf("log %d: ", status); vprintf(message, args); printf("\n"); va_end(args);
}
int main(int argc, char **argv) {   /* host <binary> <guid> <resources uri> <vr of mass> */
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { printf("dlopen failed: %s\n", dlerror()); return 1; }
    void *(*instantiate)(const char *, int, const char *, const char *, const Callbacks *,
                         int, int) = dlsym(lib, "fmi2Instantiate");
    int (*set_real)(void *, const unsigned *, size_t, const double *) =
        dlsym(lib, "fmi2SetReal");
    int (*setup)(void *, int, double, double, int, double) = dlsym(lib, "fmi2SetupExperiment");
    int (*enter)(void *) = dlsym(lib, "fmi2EnterInitializationMode");
    int (*leave)(void *) = dlsym(lib, "fmi2ExitInitializationMode");
    void (*free_instance)(void *) = dlsym(lib, "fmi2FreeInstance");
    Callbacks callbacks = {logger, calloc, free, NULL, NULL};
    void *c = instantiate("chost", 1, argv[2], argv[3], &callbacks, 0, 1);
    if (!c) { printf("instantiate: NULL\n"); return 0; }
    unsigned vr = (unsigned)atoi(argv[4]); double mass = -1.0;
    printf("setReal %d\n", set_real(c, &vr, 1, &mass));
    printf("setup %d\n", setup(c, 0, 0.0, 0.0, 0, 0.0));
    printf("enter %d\n", enter(c));
    printf("exit %d\n", leave(c));
    free_instance(c);
    return 0;
}
"""


@pytest.mark.skipif(not sys.platform.startswith("linux") or not shutil.which("cc")
                    or not sysconfig.get_config_var("Py_ENABLE_SHARED"),
                    reason="needs Linux, a C compiler and a shared libpython")
def test_c_host_needs_libpython_preloaded(fmu_dir, tmp_path):
    """What docs/fmu_hosts.md says about non-Python hosts, checked with a minimal C host."""
    host = tmp_path / "host"
    (tmp_path / "host.c").write_text(C_HOST)
    subprocess.run(["cc", "-o", str(host), str(tmp_path / "host.c"), "-ldl"], check=True)
    unzipped = tmp_path / "DrivingBeam"
    with zipfile.ZipFile(fmu_dir / "DrivingBeam.fmu") as archive:
        archive.extractall(unzipped)
    md = read_model_description(str(unzipped / "modelDescription.xml"))
    mass_vr = next(v.valueReference for v in md.modelVariables if v.name == "mass")
    args = [str(host), str(unzipped / "binaries/linux64/DrivingBeam.so"), md.guid,
            (unzipped / "resources").as_uri(), str(mass_vr)]
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONHOME")}

    bare = subprocess.run(args, env=env, capture_output=True, text=True, timeout=60)
    assert bare.returncode == 0, bare.stdout + bare.stderr
    assert "log 3: cannot load" in bare.stdout and "undefined symbol" in bare.stdout
    assert "instantiate: NULL" in bare.stdout

    libpython = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
    site = os.pathsep.join(sorted({sysconfig.get_path("purelib"), sysconfig.get_path("platlib")}))
    env.update(LD_PRELOAD=str(libpython), PYTHONPATH=site)
    preloaded = subprocess.run(args, env=env, capture_output=True, text=True, timeout=60)
    assert preloaded.returncode == 0, preloaded.stdout + preloaded.stderr
    out = preloaded.stdout
    assert "setReal 0" in out and "enter 0" in out, out
    assert re.search(r"log 3: .*mass must be > 0 \(allowed range \(0, inf\)\)", out), out
    assert f"exit {FMI2_ERROR}" in out, out


@pytest.mark.parametrize("name", NAMES)
def test_the_script_pythonfmu_runs_at_every_instantiation_is_two_lines(fmu_dir, name):
    """pythonfmu compiles and runs the script named in slavemodule.txt again at every
    fmi2Instantiate: it only imports the model class from its own module (the model's
    code, fmu_sources/<name>.py, is compiled once per process)."""
    with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as archive:
        module = archive.read("resources/slavemodule.txt").decode()
        loader = archive.read(f"resources/{module}.py").decode()
        model = archive.read(f"resources/{module.replace('_', '_model_', 1)}.py").decode()
    assert module == slave_module_name(name)
    assert loader.splitlines() == [
        f"from {name}_model_{module.rsplit('_', 1)[1]} import {name}",
        f"from {bundled_package(fmu_dir / f'{name}.fmu')}.fmi.slave_support import "
        "hold_namespace; hold_namespace(globals())"]
    assert f"class {name}(" in model and "from piezofmu." not in model


_REINSTANTIATE = """
import gc, sys
from piezofmu.cosim.instance import FmuInstance
fmu, name, module = sys.argv[1:]
counts = []
for i in range(12):
    FmuInstance(fmu, f"i{i}").close()
    gc.collect()        # what the script's runs left behind is freed
    counts.append(sys.getrefcount(vars(sys.modules[module])))
print(counts)
"""


@pytest.mark.parametrize("name", ["DrivingBeam", "ContactForce"])
def test_many_instantiations_keep_the_scripts_namespace(fmu_dir, name):
    """pythonfmu drops a reference to the script module's dict after every run of the
    script that it never took; the script gives it one each time (hold_namespace), so the
    dict's count stays put and the process does not crash at the second instantiation."""
    done = subprocess.run([sys.executable, "-c", _REINSTANTIATE, str(fmu_dir / f"{name}.fmu"),
                           name, slave_module_name(name)], capture_output=True, text=True,
                          timeout=120, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert done.returncode == 0, done.stderr
    counts = json.loads(done.stdout.strip().splitlines()[-1])
    assert len(set(counts)) == 1, counts
