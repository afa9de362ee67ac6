"""Build the FMUs from ``fmu_sources/`` with pythonfmu, then finish them.

What pythonfmu 0.7 leaves to do, and why:
  * Bundling: the physics is copied into each FMU as a package named ``_piezofmu_<hash>``
    (hash of the sources), and the script's ``piezofmu`` imports are rewritten to it. In a
    Python host every FMU shares ``sys.modules`` (pythonfmu issue 228); a unique name keeps
    an installed ``piezofmu`` or another build from shadowing the FMU's own code.
  * modelDescription.xml: units (UnitDefinitions), min/max, ModelStructure with
    InitialUnknowns and dependencies, a GUID derived from the content, no build date, so
    that a rebuild gives the same bytes.
  * Binaries: on Linux the FMU's library is a small shim (``fmu_sources/shim``) over
    pythonfmu's, so that a rejected parameter returns fmi2Error instead of fmi2Fatal.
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

from ..fmi.variables import FEEDTHROUGH, FMUS, UNITS

ROOT = Path(__file__).resolve().parents[2]
SOURCES = ROOT / "fmu_sources"
PACKAGE = Path(__file__).resolve().parents[1]
DEFAULT_OUT = Path("build/fmus")
REQUIREMENTS = "numpy>=1.24\nscipy>=1.10\n"
_BUNDLED = ("physics", "fmi")
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def source_files() -> list[Path]:
    """Every file that goes into an FMU, in a fixed order."""
    files = [p for sub in _BUNDLED for p in sorted((PACKAGE / sub).glob("*.py"))]
    files += sorted(SOURCES.glob("*.py")) + sorted((SOURCES / "shim").glob("*.c"))
    return files


def source_hash() -> str:
    """Short SHA-256 over the bundled sources (names and contents)."""
    digest = hashlib.sha256()
    for path in source_files():
        digest.update(path.relative_to(ROOT).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:12]


def bundled_package_name() -> str:
    return f"_piezofmu_{source_hash()}"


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
    script = (SOURCES / f"{name}.py").read_text()
    script = re.sub(r"^from piezofmu\.", f"from {package}.", script, flags=re.M)
    (work / f"{name}.py").write_text(script)
    (work / "requirements.txt").write_text(REQUIREMENTS)
    return pkg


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
        sys.path.insert(0, str(stage))
        try:
            FmuBuilder.build_FMU(stage / f"{name}.py", dest=raw,
                                 project_files=[pkg, stage / "requirements.txt"],
                                 canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        finally:  # forget the staged modules: later FMUs in this process load their own
            sys.path.remove(str(stage))
            for module in [m for m in sys.modules
                           if m == name or m == pkg.name or m.startswith(pkg.name + ".")]:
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
            ET.SubElement(unit_el, "BaseUnit", {k: str(v) for k, v in UNITS[unit].items()})
        root.insert(list(root).index(root.find("CoSimulation")) + 1, units)

    # Beam outputs at a communication point depend on the state only (the inputs act over
    # the next step); the controller and the contact force are direct feedthroughs of the
    # inputs that FEEDTHROUGH lists for each output.
    depends = FEEDTHROUGH.get(name, {})
    name_of = {index: var for var, index in index_of.items()}
    root.remove(root.find("ModelStructure"))
    structure = ET.SubElement(root, "ModelStructure")
    out_el = ET.SubElement(structure, "Outputs")
    init_el = ET.SubElement(structure, "InitialUnknowns")
    for index in outputs:
        on = sorted(index_of[var] for var in depends.get(name_of[index], ()))
        attrib = {"index": str(index), "dependencies": " ".join(str(i) for i in on)}
        if on:
            attrib["dependenciesKind"] = " ".join("dependent" for _ in on)
        ET.SubElement(out_el, "Unknown", attrib)
        ET.SubElement(init_el, "Unknown", attrib)
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def shim_binaries(name: str, files: dict, tmp: Path) -> dict:
    """Replace pythonfmu's Linux library by the fmi2Error shim; returns name -> bytes."""
    shim = SOURCES / "shim" / "status_shim.c"
    linux = f"binaries/linux64/{name}.so"
    if not shim.exists() or linux not in files or not sys.platform.startswith("linux"):
        return {}
    output = tmp / f"{name}.so"
    subprocess.run(["cc", "-shared", "-fPIC", "-O2", "-o", str(output), str(shim), "-ldl"],
                   check=True)
    return {linux: output.read_bytes(), "binaries/linux64/pythonfmu-export.so": files[linux]}
