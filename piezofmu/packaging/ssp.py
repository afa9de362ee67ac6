"""Export a harvester config as an SSP 1.0 archive for other co-simulation tools.

``export_ssp(config, path)`` writes ``path`` (a .ssp zip) with

* ``SystemStructure.ssd``: the system (SSP 1.0 namespaces), its four components
  ``driving``, ``piezo``, ``controller`` and ``contact`` (``resources/<Model>.fmu``), their
  connectors, the connections and the config's parameter values as inline parameter
  bindings (``ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/
  ssv:ParameterSet``; Reals with their unit, Booleans, Strings);
* ``resources/DrivingBeam.fmu``, ``PiezoBimorph.fmu``, ``ImpactController.fmu``,
  ``ContactForce.fmu``: the FMUs as ``build_fmu.py`` makes them.

Other tools have no master-level impact events, so the contact is the ``ContactForce``
FMU: a compliant Hunt-Crossley contact (``piezofmu.physics.compliant_contact``) whose
stiffness k_c is the export's ``contact_stiffness``. As k_c grows, impact times and
harvested power converge to those of the event-exact orchestrator (``piezofmu.run.simulation``);
the contact then lasts about pi sqrt(mu / k_c) for n = 1 (``CompliantContact.
contact_duration`` in general), and a fixed-step master needs tens of steps per contact.

Connections (outputs to inputs):
  driving.z, driving.zdot -> contact.z_lower, contact.zdot_lower
  piezo.z, piezo.zdot     -> contact.z_upper, contact.zdot_upper
  contact.f_lower -> driving.f_contact;  contact.f_upper -> piezo.f_contact
  driving.z_base  -> controller.z_base
  controller.engaged -> contact.engaged   (mode 'controlled' only; otherwise the gate
                                           stays at its start value true)

With ``excitation.kind`` other than 'sine' the system has a fifth component,
``excitation`` (``resources/BaseExcitation.fmu``), and the beams and the controller run
with ``external_base``: excitation.a_base -> driving.a_base, piezo.a_base,
controller.a_base replaces driving.z_base -> controller.z_base. A fixed-step host holds
a_base over each step (libcosim sets no input derivatives), an error of O(step) in the
base acceleration that the contact's short step keeps small. A record's ``record_file``
is bound as the absolute path it had at export.

``ssd:DefaultExperiment`` has the config's stop time and, for libcosim (the Open
Simulation Platform), the annotation ``com.opensimulationplatform`` with
``osp:Algorithm/osp:FixedStepAlgorithm baseStepSize``: libcosim's
``cosim_ssp_execution_create`` takes its algorithm from there (without it, a step size
must be passed to the loader). Two more OSP settings, which other tools ignore:
``numWorkerThreads`` (default 0: libcosim then runs every FMU call in the thread that
steps the execution; see ``export_ssp``), and in modes without the gate an
``osp:StepSizeHint`` that lets libcosim step the controller, whose outputs nothing reads
then, only every max_step_s.
libcosim (libcosimpy 0.0.6) applies every binding, Booleans and Strings included
(``tests/test_ssp.py``). Mode 'pluck' (tips passing each other) has no compliant
counterpart here and is refused.
"""
import io
import math
from pathlib import Path
from xml.etree import ElementTree as ET

from ..run.config import load_config
from ..fmi.variables import CONTACT_FORCE, FMUS, UNITS
from .build import write_deterministic_zip
from ..run import excitation
from ..run.wiring import fmu_parameters, structural_models
from ..physics import CompliantContact
from .cache import ensure_fmus

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
OSP_ANNOTATION = "com.opensimulationplatform"

#: component name -> FMU model name (the component names are the orchestrator's keys)
COMPONENTS = {"driving": "DrivingBeam", "piezo": "PiezoBimorph",
              "controller": "ImpactController", "contact": "ContactForce"}
CONNECTIONS = [
    ("driving", "z", "contact", "z_lower"), ("driving", "zdot", "contact", "zdot_lower"),
    ("piezo", "z", "contact", "z_upper"), ("piezo", "zdot", "contact", "zdot_upper"),
    ("contact", "f_lower", "driving", "f_contact"), ("contact", "f_upper", "piezo", "f_contact"),
    ("driving", "z_base", "controller", "z_base"),
]
GATE = ("controller", "engaged", "contact", "engaged")
EXCITATION = ("excitation", "BaseExcitation")
EXCITATION_CONNECTIONS = [("excitation", "a_base", key, "a_base")
                          for key in ("driving", "piezo", "controller")]
DEFAULT_CONTACT_STIFFNESS = 1.0e8      # N/m^1.5 (Hertz): power within 0.1 % of the orchestrator's
                                       # for examples/model1_bounce.toml (tests/test_ssp.py)
DEFAULT_EXPONENT = 1.5
POINTS_PER_CONTACT = 30               # default step: this many steps per contact
_CONTACT_PHYSICS = ("stiffness", "exponent", "restitution", "rest_gap", "min_approach_speed")
REFERENCE_APPROACH_SPEED = 1.0         # m/s, for the default step (faster: shorter contact)
#: The name of every component's inline parameter set: Ecos joins the sets of one name
#: into one system-wide set and applies it by that name (EcosSimulation.init).
PARAMETER_SET = "initialValues"


def contact_parameters(config: dict, contact_stiffness: float = DEFAULT_CONTACT_STIFFNESS,
                       contact_exponent: float = DEFAULT_EXPONENT) -> dict:
    """ContactForce parameter values for a config (the rest at the FMU's start values)."""
    c = config["contact"]
    values = {var.name: var.start for var in CONTACT_FORCE if var.causality == "parameter"}
    values.update(stiffness=float(contact_stiffness), exponent=float(contact_exponent),
                  restitution=c["restitution"], rest_gap=c["gap_m"])
    return values


def compliant_contact(config: dict, contact_stiffness: float = DEFAULT_CONTACT_STIFFNESS,
                      contact_exponent: float = DEFAULT_EXPONENT) -> CompliantContact:
    """The physics of the ContactForce FMU for a config (ValueError for bad values)."""
    values = contact_parameters(config, contact_stiffness, contact_exponent)
    return CompliantContact(**{name: values[name] for name in _CONTACT_PHYSICS})


def reduced_mass(config: dict) -> float:
    """mu = M_d M_p / (M_d + M_p) of the effective tip masses (kg)."""
    models = structural_models(config)
    m_d = models["driving"].effective_tip_mass
    m_p = models["piezo"].effective_tip_mass
    return m_d * m_p / (m_d + m_p)


def contact_duration(config: dict, contact_stiffness: float = DEFAULT_CONTACT_STIFFNESS,
                     contact_exponent: float = DEFAULT_EXPONENT,
                     approach_speed: float = REFERENCE_APPROACH_SPEED) -> float:
    """Duration (s) of an elastic collision of the two tips at ``approach_speed``."""
    contact = compliant_contact(config, contact_stiffness, contact_exponent)
    return contact.contact_duration(reduced_mass(config), approach_speed)


def default_step_size(config: dict, contact_stiffness: float = DEFAULT_CONTACT_STIFFNESS,
                      contact_exponent: float = DEFAULT_EXPONENT) -> float:
    """A communication step (s) resolving a contact at 1 m/s with POINTS_PER_CONTACT steps,
    rounded down to a whole number of nanoseconds (libcosim's clock) and at most the
    config's max_step_s."""
    duration = contact_duration(config, contact_stiffness, contact_exponent)
    step = min(duration / POINTS_PER_CONTACT, config["simulation"]["max_step_s"])
    return max(math.floor(step * 1e9), 1) * 1e-9


def export_ssp(config, path, fmu_dir=None, contact_stiffness: float = DEFAULT_CONTACT_STIFFNESS,
               contact_exponent: float = DEFAULT_EXPONENT, step_size: float | None = None,
               stop_time: float | None = None, worker_threads: int | None = 0) -> Path:
    """Write the SSP archive of ``config`` (dict or TOML path) to ``path``; return it.

    ``fmu_dir``: where the built FMUs are (default: the cache of ``piezofmu.packaging.cache``,
    built there if missing). ``contact_stiffness`` k_c (N/m^n) and ``contact_exponent`` n
    of the compliant contact. ``step_size`` (s) for the OSP fixed-step annotation; default
    ``default_step_size``. ``stop_time`` (s): the DefaultExperiment's, default the
    config's ``simulation.stop_time_s``. ``worker_threads``: libcosim's
    ``numWorkerThreads`` (None: libcosim's default, one fewer than the cores). The default
    0 makes libcosim's thread pool run each FMU call in the calling thread: the Python FMUs
    share one interpreter lock, so worker threads never run them in parallel, and every
    call from a thread Python does not know makes pythonfmu create and destroy a Python
    thread state (PyGILState_Ensure/Release: an mmap, a munmap and two thread wake-ups per
    call), which cost some 300 us of the 400-500 us of a communication step of model I
    with one worker thread (benchmarks/ssp_step.py measures both).
    """
    if not isinstance(config, dict):
        config = load_config(config)
    mode = config["contact"]["mode"]
    if mode == "pluck":
        raise ValueError("contact.mode 'pluck' cannot be exported: the compliant contact "
                         "of the SSP is one-sided (modes 'bounce' and 'controlled' only)")
    if step_size is None:
        step_size = default_step_size(config, contact_stiffness, contact_exponent)
    if not (math.isfinite(step_size) and step_size > 0.0):
        raise ValueError(f"step_size must be > 0, got {step_size!r}")
    stop_time = config["simulation"]["stop_time_s"] if stop_time is None else stop_time
    parameters = fmu_parameters(config)
    parameters["contact"] = contact_parameters(config, contact_stiffness, contact_exponent)
    compliant_contact(config, contact_stiffness, contact_exponent)  # the FMU's checks, now

    fmu_dir = ensure_fmus(fmu_dir)
    connections = CONNECTIONS + ([GATE] if mode == "controlled" else [])
    components = dict(COMPONENTS)
    if excitation.is_external(config):
        components[EXCITATION[0]] = EXCITATION[1]
        zb, zbd = excitation.start_motion(config["excitation"])
        for key in ("driving", "piezo", "controller"):
            parameters[key].update(z_base_start=zb, zdot_base_start=zbd)
        connections = [c for c in connections if c[3] != "z_base"] + EXCITATION_CONNECTIONS
    # Without the gate nothing reads the controller: libcosim may step it rarely.
    hints = {} if mode == "controlled" else {
        "controller": max(step_size, config["simulation"]["max_step_s"])}
    files = {"SystemStructure.ssd": system_structure(parameters, connections, step_size,
                                                     stop_time, name=f"piezofmu_{mode}",
                                                     worker_threads=worker_threads,
                                                     step_hints=hints,
                                                     components=components)}
    for model in components.values():
        files[f"resources/{model}.fmu"] = (Path(fmu_dir) / f"{model}.fmu").read_bytes()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_deterministic_zip(path, files)
    return path


def fmpy_parameter_set(path):
    """The archive's inline bindings as the ``parameter_set`` of ``fmpy.ssp.simulate_ssp``
    (which applies no inline binding itself): Reals and Booleans named
    ``component.variable``. fmpy.ssp cannot set Strings, so a lumped beam with
    ``parameters_from = 'geometry'`` is given the values its geometry yields (mass,
    stiffness, coupling, capacitance: the same model, to rounding); any other String away
    from the FMU's start value (an ``euler_bernoulli`` model, a BaseExcitation ``kind``)
    raises ValueError."""
    from fmpy.ssp.ssd import Parameter, ParameterSet, read_ssd

    result = ParameterSet(name=PARAMETER_SET)
    for component in read_ssd(str(path)).system.elements:
        model = dict(COMPONENTS, **dict([EXCITATION]))[component.name]
        declared = {var.name: var for var in FMUS[model]}
        values = {p.name: _typed(declared[p.name], p.value)
                  for binding in component.parameterBindings
                  for values in binding.parameterValues for p in values.parameters}
        values = _without_geometry(component.name, declared, values)
        for name, value in values.items():
            var = declared[name]
            if var.kind == "String":
                if value != var.start:
                    raise ValueError(
                        f"fmpy.ssp cannot set String parameters: {component.name}.{name} = "
                        f"{value!r} (the FMU's start value is {var.start!r}); run this "
                        "archive in libcosim or Ecos")
                continue
            parameter = Parameter(name=f"{component.name}.{name}")
            parameter.type, parameter.value = var.kind, value
            result.parameters.append(parameter)
    return result


def _typed(var, text):
    if var.kind == "Boolean":
        return str(text).lower() == "true"
    return float(text) if var.kind == "Real" else text


def _without_geometry(component: str, declared: dict, values: dict) -> dict:
    """A lumped beam's geometry replaced by the lumped values it yields (see above)."""
    from ..fmi.beam_slave import driving_beam_from, piezo_bimorph_from

    factory = {"driving": driving_beam_from, "piezo": piezo_bimorph_from}.get(component)
    full = {var.name: var.start for var in declared.values() if var.causality == "parameter"}
    full.update(values)
    if factory is None or full["parameters_from"] != "geometry" or full["model"] != "lumped":
        return values
    model = factory(full).model
    lumped = {"mass": model.mass_q, "stiffness": model.stiffness_q}
    if model.electrical is not None:
        lumped.update(coupling=model.electrical.theta,
                      capacitance=model.electrical.capacitance)
    return {**{k: v for k, v in values.items() if k != "parameters_from"}, **lumped}


def _ssp_unit(var) -> str | None:
    """The unit of ``var`` for the SSD: SSP units need base-unit exponents (N/m^n has none)."""
    return var.unit if var.unit and UNITS[var.unit] is not None else None


def _format(value) -> str:
    return repr(float(value))


def system_structure(parameters: dict, connections: list, step_size: float, stop_time: float,
                     name: str = "piezofmu", worker_threads: int | None = None,
                     step_hints: dict | None = None, components: dict | None = None) -> bytes:
    """SystemStructure.ssd (bytes) for ``parameters`` {component: {variable: value}}.

    ``step_hints`` {component: step (s)}: OSP ``osp:StepSizeHint`` annotations (libcosim
    steps such a component every round(hint / step_size) base steps).
    """
    step_hints = step_hints or {}
    components = COMPONENTS if components is None else components
    root = ET.Element("ssd:SystemStructureDescription", {
        "xmlns:ssd": SSD, "xmlns:ssc": SSC, "xmlns:ssv": SSV, "xmlns:osp": OSP,
        "version": "1.0", "name": name,
        "generationTool": "piezofmu.packaging.ssp"})
    system = ET.SubElement(root, "ssd:System", {
        "name": "harvester",
        "description": "Impact-driven piezoelectric energy harvester with a compliant contact"})
    elements = ET.SubElement(system, "ssd:Elements")
    used_units = set()
    for component, model in components.items():
        element = ET.SubElement(elements, "ssd:Component", {
            "name": component, "type": "application/x-fmu-sharedlibrary",
            "source": f"resources/{model}.fmu"})
        connectors = ET.SubElement(element, "ssd:Connectors")
        declared = {var.name: var for var in FMUS[model]}
        connected = {(end, into) for _, _, end, into in connections}
        for var in FMUS[model]:
            if var.causality not in ("input", "output", "parameter"):
                continue
            if var.causality == "input" and (component, var.name) not in connected:
                continue     # fmpy.ssp would wire an unconnected input to some output
            connector = ET.SubElement(connectors, "ssd:Connector",
                                      {"name": var.name, "kind": var.causality})
            typed = ET.SubElement(connector, f"ssc:{var.kind}")
            if var.kind == "Real" and _ssp_unit(var):
                typed.set("unit", var.unit)
                used_units.add(var.unit)
        values = parameters.get(component, {})
        if values:
            bindings = ET.SubElement(element, "ssd:ParameterBindings")
            binding = ET.SubElement(bindings, "ssd:ParameterBinding")
            inline = ET.SubElement(binding, "ssd:ParameterValues")
            pset = ET.SubElement(inline, "ssv:ParameterSet",
                                 {"version": "1.0", "name": PARAMETER_SET})
            params = ET.SubElement(pset, "ssv:Parameters")
            for variable, value in values.items():
                var = declared[variable]       # KeyError: a parameter the FMU lacks
                param = ET.SubElement(params, "ssv:Parameter", {"name": variable})
                if var.kind == "Real":
                    attrib = {"value": _format(value)}
                    if _ssp_unit(var):
                        attrib["unit"] = var.unit
                    ET.SubElement(param, "ssv:Real", attrib)
                elif var.kind == "Boolean":
                    ET.SubElement(param, "ssv:Boolean", {"value": "true" if value else "false"})
                else:
                    ET.SubElement(param, "ssv:String", {"value": str(value)})
        if component in step_hints:
            notes = ET.SubElement(element, "ssd:Annotations")
            note = ET.SubElement(notes, "ssc:Annotation", {"type": OSP_ANNOTATION})
            ET.SubElement(note, "osp:StepSizeHint", {"value": _format(step_hints[component])})
    links = ET.SubElement(system, "ssd:Connections")
    for start, out, end, into in connections:
        ET.SubElement(links, "ssd:Connection", {"startElement": start, "startConnector": out,
                                                "endElement": end, "endConnector": into})
    units = ET.SubElement(root, "ssd:Units")
    for unit in sorted(used_units):
        unit_el = ET.SubElement(units, "ssc:Unit", {"name": unit})
        ET.SubElement(unit_el, "ssc:BaseUnit", {k: str(v) for k, v in UNITS[unit].items()})
    experiment = ET.SubElement(root, "ssd:DefaultExperiment",
                               {"startTime": "0.0", "stopTime": _format(stop_time)})
    annotations = ET.SubElement(experiment, "ssd:Annotations")
    annotation = ET.SubElement(annotations, "ssc:Annotation", {"type": OSP_ANNOTATION})
    algorithm = ET.SubElement(annotation, "osp:Algorithm")
    fixed = {"baseStepSize": _format(step_size)}
    if worker_threads is not None:
        fixed["numWorkerThreads"] = str(int(worker_threads))
    ET.SubElement(algorithm, "osp:FixedStepAlgorithm", fixed)
    ET.indent(root)
    out = io.BytesIO()
    ET.ElementTree(root).write(out, encoding="utf-8", xml_declaration=True)
    return out.getvalue()
