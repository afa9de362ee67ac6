"""Build the FMUs from ``fmu_sources/`` with pythonfmu, then finish them.

What pythonfmu 0.7 leaves to do, and why:
  * Bundling: the physics is copied into each FMU as a package named ``_piezofmu_<hash>``
    (hash of the sources), and the model's script (``fmu_sources/<Model>.py``, its
    ``piezofmu`` imports rewritten to it) is the module ``<Model>_model_<hash>``. The
    script pythonfmu loads, the module ``<Model>_<hash>``, imports the model class from
    there (``loader_script``: pythonfmu runs it again at every instantiation). In
    a Python host every FMU shares ``sys.modules`` (pythonfmu issue 228); unique names keep
    an installed ``piezofmu`` or another build from shadowing the FMU's own code.
  * ``needsExecutionTool="false"``: the FMU holds its code (it needs a Python in the host's
    process, which ``resources/requirements.txt`` and docs/fmu_hosts.md state; FMI Library
    hosts such as PyFMI refuse FMUs that declare an execution tool).
  * modelDescription.xml: units (UnitDefinitions), min/max, ModelStructure with
    InitialUnknowns and dependencies, a GUID derived from the content, no build date, so
    that a rebuild gives the same bytes.
  * Binaries: on Linux the FMU's library is a small shim (``fmu_sources/shim``) over
    pythonfmu's, so that a rejected call returns fmi2Error instead of fmi2OK or fmi2Fatal
    (and an fmi2GetReal of outputs the slave has published is answered without Python;
    fmi2DoStep and the FMU state calls go into the slave without pythonfmu's per-call C++,
    ``piezofmu/fmi/shim.py``).
    The shim ships compiled (``fmu_sources/shim/linux64/status_shim.so``, built from the
    source with the source's SHA-256 inside), so no C compiler is needed; only a changed
    ``status_shim.c`` is compiled again (``python build_fmu.py --refresh-shim``).
  * ``resources/requirements.txt`` with the Python packages the FMU imports.
"""
import hashlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from .versions import file_version, settled
from ..fmi.variables import (FEEDTHROUGH, FMUS, INITIAL_DEPENDENCIES, INTERPOLATED_INPUTS,
                              OUTPUT_DERIVATIVE_ORDER, UNITS)

ROOT = Path(__file__).resolve().parents[2]
SOURCES = ROOT / "fmu_sources"
PACKAGE = Path(__file__).resolve().parents[1]
DEFAULT_OUT = Path("build/fmus")
REQUIREMENTS = "numpy>=1.24\nscipy>=1.10\n"
SHIM_SOURCE = SOURCES / "shim" / "status_shim.c"
PREBUILT_SHIM = SOURCES / "shim" / "linux64" / "status_shim.so"
_BUNDLED = ("physics", "fmi")
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def source_files() -> list[Path]:
    """Every file that goes into an FMU, in a fixed order."""
    return [Path(path) for path in _source_paths()]


#: (folder, suffix) of the files that go into an FMU, in their order
_SOURCE_FOLDERS = tuple((str(PACKAGE / sub), ".py") for sub in _BUNDLED) + \
    ((str(SOURCES), ".py"), (str(SOURCES / "shim"), ".c"))


def _source_paths() -> list[str]:
    """``source_files`` as strings (every run asks, through ``source_hash``: os.scandir and
    no Path objects, a fifth of the cost of pathlib's glob)."""
    return [path for folder, suffix in _SOURCE_FOLDERS
            for path in sorted(entry.path for entry in os.scandir(folder)
                               if entry.name.endswith(suffix))]


_hashes: dict = {}     # the sources' (path, version) -> their hash, in this process


def source_hash() -> str:
    """Short SHA-256 over the bundled sources (names and contents); computed once per
    settled version of the files (``versions``), as every run asks."""
    signature = tuple((path, file_version(path)) for path in _source_paths())
    short = _hashes.get(signature)
    if short is None:
        digest = hashlib.sha256()
        for name, _ in signature:
            path = Path(name)
            digest.update(path.relative_to(ROOT).as_posix().encode())
            digest.update(path.read_bytes())
        short = digest.hexdigest()[:12]
        if all(settled(version) for _, version in signature):
            _hashes[signature] = short
    return short


def bundled_package_name() -> str:
    return f"_piezofmu_{source_hash()}"


def slave_module_name(name: str) -> str:
    """The module name of an FMU's script: unique per build, like the bundled package."""
    return f"{name}_{source_hash()}"


def _stage(name: str, work: Path) -> Path:
    """Copy the script (imports rewritten) and the bundled package into ``work``."""
    package = bundled_package_name()
    pkg = work / package
    pkg.mkdir()
    (pkg / "__init__.py").write_text(
        '"""piezofmu physics, bundled into an FMU."""\nimport os\n\n'
        '# one BLAS thread (see piezofmu/__init__.py): set before numpy loads, if it has not\n'
        'os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")\n')
    for sub in _BUNDLED:
        shutil.copytree(PACKAGE / sub, pkg / sub, ignore=shutil.ignore_patterns("__pycache__"))
    model = (SOURCES / f"{name}.py").read_text()
    model = re.sub(r"^from piezofmu\.", f"from {package}.", model, flags=re.M)
    (work / f"{model_module_name(name)}.py").write_text(model)
    (work / f"{slave_module_name(name)}.py").write_text(loader_script(name))
    (work / "requirements.txt").write_text(REQUIREMENTS)
    return pkg


def model_module_name(name: str) -> str:
    """The module name of the FMU's model (``fmu_sources/<name>.py``), beside the loader
    script (a module of its own, as the loader: a new module of the shared bundled package
    would be looked for in the folder of the first FMU that imported the package, which a
    host may have removed since)."""
    return f"{name}_model_{source_hash()}"


def loader_script(name: str) -> str:
    """The script pythonfmu's library loads: the model class imported from its module
    (``model_module_name``).

    At every fmi2Instantiate pythonfmu 0.7 compiles the whole script and runs it again in
    its module's namespace, then regex-matches the MRO of every class it defined or
    imported (PySlaveInstance.cpp, ``findClass``): two short lines cost that little. It
    then drops a reference to the module's dict that it never took (``Py_DECREF(pGlobals)``):
    each run of the script gives it one (``hold_namespace``), else the dict is freed and
    the second instantiation crashes."""
    package = bundled_package_name()
    return (f"from {model_module_name(name)} import {name}\n"
            f"from {package}.fmi.slave_support import hold_namespace; "
            f"hold_namespace(globals())\n")


def build_all(out: Path = DEFAULT_OUT) -> list[Path]:
    """Build every FMU of ``FMUS`` into ``out``; return the paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return [build_one(name, out) for name in FMUS]


def build_one(name: str, out: Path) -> Path:
    """Build one FMU into ``out`` / ``name``.fmu."""
    from pythonfmu.builder import FmuBuilder

    with tempfile.TemporaryDirectory(prefix=f"piezofmu_{name}_") as tmp:
        tmp = Path(tmp)
        stage, raw = tmp / "stage", tmp / "raw"
        stage.mkdir()
        pkg = _stage(name, stage)
        module_name, model = slave_module_name(name), model_module_name(name)
        sys.path.insert(0, str(stage))
        try:
            FmuBuilder.build_FMU(stage / f"{module_name}.py", dest=raw,
                                 project_files=[pkg, stage / f"{model}.py",
                                                stage / "requirements.txt"],
                                 canGetAndSetFMUstate=True, canSerializeFMUstate=True,
                                 needsExecutionTool=False)
        finally:  # forget the staged modules: later FMUs in this process load their own
            sys.path.remove(str(stage))
            for module in [m for m in sys.modules if m in (module_name, model, pkg.name)
                           or m.startswith(pkg.name + ".")]:
                del sys.modules[module]
        with zipfile.ZipFile(raw / f"{name}.fmu") as archive:
            files = {n: archive.read(n) for n in archive.namelist() if not n.endswith("/")}
        files["modelDescription.xml"] = finish_model_description(
            files["modelDescription.xml"], name)
        files.update(shim_binaries(name, files, tmp))
        target = out / f"{name}.fmu"
        write_deterministic_zip(target, files)
        return target


def write_deterministic_zip(target: Path, files: dict):
    """Zip ``files`` (name -> bytes) in sorted order with fixed dates and permissions.

    Written to a temporary file beside ``target`` and renamed over it: a reader sees the
    old file or the whole new one, never a part (a build killed mid-write leaves no FMU)."""
    target = Path(target)
    part = target.with_name(f".{target.name}.{os.getpid()}.part")
    try:
        with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as archive:
            for arcname in sorted(files):
                info = zipfile.ZipInfo(arcname, date_time=_ZIP_DATE)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                archive.writestr(info, files[arcname])
        os.replace(part, target)
    finally:
        part.unlink(missing_ok=True)


def finish_model_description(xml: bytes, name: str) -> bytes:
    """Add units, ranges, ModelStructure and a content GUID to pythonfmu's description."""
    root = ET.fromstring(xml)
    declared = {v.name: v for v in FMUS[name]}
    root.set("guid", "{%s}" % uuid.uuid5(uuid.NAMESPACE_URL, f"piezofmu/{name}/{source_hash()}"))
    root.attrib.pop("generationDateAndTime", None)
    root.set("generationTool", "piezofmu build_fmu.py (pythonfmu)")
    # input/output derivatives: the shim's derivative channel (piezofmu/fmi/derivatives.py)
    cosim = root.find("CoSimulation")
    cosim.set("canInterpolateInputs", "true" if name in INTERPOLATED_INPUTS else "false")
    if name in OUTPUT_DERIVATIVE_ORDER:
        cosim.set("maxOutputDerivativeOrder", str(OUTPUT_DERIVATIVE_ORDER[name]))

    variables = root.find("ModelVariables")
    used_units = set()
    index_of, outputs = {}, []
    for index, sv in enumerate(variables.findall("ScalarVariable"), start=1):
        var = declared[sv.get("name")]
        index_of[var.name] = index
        typed = sv[0]
        if var.unit:
            typed.set("unit", var.unit)
            used_units.add(var.unit)
        for bound in ("min", "max"):
            if getattr(var, bound) is not None:
                typed.set(bound, repr(float(getattr(var, bound))))
        if var.causality == "output":
            outputs.append(index)

    if used_units:
        units = ET.Element("UnitDefinitions")
        for unit in sorted(used_units):
            unit_el = ET.SubElement(units, "Unit", name=unit)
            if UNITS[unit] is not None:
                ET.SubElement(unit_el, "BaseUnit", {k: str(v) for k, v in UNITS[unit].items()})
        root.insert(list(root).index(root.find("CoSimulation")) + 1, units)

    # Outputs: beam outputs at a communication point depend on the state only (the inputs
    # act over the next step); the controller and the contact force are direct feedthroughs
    # of the inputs FEEDTHROUGH lists. InitialUnknowns: INITIAL_DEPENDENCIES.
    name_of = {index: var for var, index in index_of.items()}
    root.remove(root.find("ModelStructure"))
    structure = ET.SubElement(root, "ModelStructure")
    out_el = ET.SubElement(structure, "Outputs")
    init_el = ET.SubElement(structure, "InitialUnknowns")
    for index in outputs:
        var = name_of[index]
        ET.SubElement(out_el, "Unknown", _unknown(index, FEEDTHROUGH.get(name, {}).get(var, ()),
                                                   index_of))
        initial = INITIAL_DEPENDENCIES.get(name, {})
        if var in initial:
            ET.SubElement(init_el, "Unknown", _unknown(index, initial[var], index_of))
        else:
            ET.SubElement(init_el, "Unknown", {"index": str(index)})
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def _unknown(index: int, depends_on, index_of: dict) -> dict:
    """Attributes of a ModelStructure Unknown that depends on the variables ``depends_on``."""
    on = sorted(index_of[var] for var in depends_on)
    attrib = {"index": str(index), "dependencies": " ".join(str(i) for i in on)}
    if on:
        attrib["dependenciesKind"] = " ".join("dependent" for _ in on)
    return attrib


def shim_binaries(name: str, files: dict, tmp: Path) -> dict:
    """Replace pythonfmu's Linux library by the fmi2Error shim; returns name -> bytes."""
    linux = f"binaries/linux64/{name}.so"
    if linux not in files:
        return {}
    return {linux: shim_library(), "binaries/linux64/pythonfmu-export.so": files[linux]}


def shim_marker() -> bytes:
    """The text a shim built from the current ``status_shim.c`` carries."""
    digest = hashlib.sha256(SHIM_SOURCE.read_bytes()).hexdigest()
    return b"piezofmu status shim, source sha256 " + digest.encode()


def shim_library() -> bytes:
    """The compiled shim: the shipped one if it was built from the current source, else
    compiled here (needs a C compiler: $CC or cc)."""
    if PREBUILT_SHIM.exists() and shim_marker() in PREBUILT_SHIM.read_bytes():
        return PREBUILT_SHIM.read_bytes()
    with tempfile.TemporaryDirectory(prefix="piezofmu_shim_") as tmp:
        return compile_shim(Path(tmp) / "status_shim.so").read_bytes()


def compile_shim(output: Path) -> Path:
    """Compile ``status_shim.c`` into ``output`` (x86-64 Linux, stripped, deterministic)."""
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not compiler:
        raise RuntimeError(
            f"{SHIM_SOURCE.name} changed since {PREBUILT_SHIM.relative_to(ROOT)} was built "
            "and no C compiler was found ($CC, cc or gcc): install one, or run "
            "`python build_fmu.py --refresh-shim` where there is one and commit the result")
    digest = shim_marker().rsplit(b" ", 1)[1].decode()
    # the relative source name and -s keep paths out of the binary: same bytes anywhere;
    # -ffp-contract=off: sums and products as written (no fused multiply-add on a target
    # that has it), the bits the slave's steps and the armed steps share
    subprocess.run([compiler, "-shared", "-fPIC", "-O2", "-ffp-contract=off", "-s", "-Wall",
                    f'-DSHIM_SOURCE_SHA256="{digest}"', "-o", str(Path(output).resolve()),
                    SHIM_SOURCE.name, "-ldl"], cwd=SHIM_SOURCE.parent, check=True)
    return Path(output)


def refresh_prebuilt_shim() -> Path:
    """Compile the shipped shim from the current source (for maintainers)."""
    PREBUILT_SHIM.parent.mkdir(parents=True, exist_ok=True)
    return compile_shim(PREBUILT_SHIM)
