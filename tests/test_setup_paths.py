"""What a run's setup does once rather than per run, per point or per instance.

  * ``load_config`` checks the physics from the structural models, the base motion and the
    controller: the beams' stepping machinery (``ExactLTI``) is the FMUs' to build;
  * a config file parsed once (``read_toml``) gives the configs its loads give, and is left
    as it was (a sweep validates every point from one parse);
  * a slave's declared variables give one ``Layout`` per list and process, shared by its
    instances, with where its Real outputs go in the shim's table (``Slots``, per list and
    first names); pythonfmu's registry of them is made only for the model description
    (``to_xml``, at build time), in value reference order;
  * instances of one FMU file share its variables by name, and set their parameters with
    one call per FMI type, straight to the FMI functions.
"""
import copy
import sys
from pathlib import Path

import pytest

from piezofmu.cosim.instance import FmuError
from piezofmu.fmi.slave_support import SlaveCore
from piezofmu.fmi.variables import DRIVING_BEAM, PIEZO_BIMORPH
from piezofmu.packaging.build import slave_module_name
from piezofmu.physics import exact
from piezofmu.run.config import ConfigError, load_config, read_toml

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = sorted((ROOT / "examples").glob("*.toml"))
BOUNCE = ROOT / "examples" / "model1_bounce.toml"
CONTROLLED = ROOT / "tests" / "data" / "model2_resonance.toml"


def test_load_config_builds_no_stepping_machinery(monkeypatch):
    def refused(*args, **kwargs):
        raise AssertionError("load_config built a beam's ExactLTI")
    monkeypatch.setattr(exact.ExactLTI, "__init__", refused)
    for path in EXAMPLES + [CONTROLLED]:
        assert load_config(path)["contact"]["mode"] in ("bounce", "controlled", "pluck")
    # the physics is still checked at load: the slider crank that cannot close, the overlap
    with pytest.raises(ConfigError, match="rod_length must be >= crank_radius"):
        load_config(CONTROLLED, {"controller.rod_length_m": 1e-4})
    with pytest.raises(ConfigError, match="initial state overlaps the tips by 0.001 m"):
        load_config(BOUNCE, {"initial.driving_z_m": 0.001 + load_config(BOUNCE)["contact"]
                             ["gap_m"]})


def test_a_parsed_config_gives_the_loads_and_stays_as_it_was():
    raw = read_toml(BOUNCE)
    before = copy.deepcopy(raw)
    for overrides in ({"excitation.frequency_hz": 9.0},
                      {"contact.stick_velocity_m_per_s": None, "output.format": "hdf5"}):
        assert load_config(BOUNCE, overrides, raw) == load_config(BOUNCE, overrides)
        assert raw == before
    with pytest.raises(ConfigError, match="config file .*missing.toml not found"):
        read_toml(ROOT / "missing.toml")


class _Registry:
    """A stand-in for pythonfmu's Fmi2Slave.register_variable."""

    def __init__(self):
        self.registered = []

    def register_variable(self, var):
        self.registered.append(var)


def test_instances_share_the_layout_and_skip_pythonfmus_registry():
    one, two = _Registry(), _Registry()
    first, second = SlaveCore(one, DRIVING_BEAM), SlaveCore(two, DRIVING_BEAM)
    assert first.layout is second.layout and first.declared is second.declared
    assert SlaveCore(one, PIEZO_BIMORPH).layout is not first.layout
    assert one.registered == two.registered == []
    first.values["z_start"] = 0.5                    # the values are each instance's own
    assert second.values["z_start"] == 0.0
    assert [first.declared[vr].name for vr in sorted(first.declared)] == \
        [var.name for var in DRIVING_BEAM]
    first.register()
    assert [var.name for var in one.registered] == [var.name for var in DRIVING_BEAM]


def test_the_published_tables_slots_are_made_once_per_variables_list():
    import ctypes
    from piezofmu.fmi.beam_slave import BeamFmu
    first = BeamFmu.PUBLISHED_FIRST
    one, two = SlaveCore(_Registry(), DRIVING_BEAM), SlaveCore(_Registry(), DRIVING_BEAM)
    slots = one.layout.slots(first)
    assert two.layout.slots(first) is slots and one.layout.slots() is not slots
    assert one.layout.slots() is two.layout.slots()
    outputs = [var.name for var in DRIVING_BEAM if var.kind == "Real"
               and var.causality == "output"]
    assert slots.names == tuple(n for n in first if n in outputs) + tuple(
        n for n in outputs if n not in first)
    table = list((ctypes.c_int * len(DRIVING_BEAM)).from_buffer_copy(slots.slot_bytes))
    assert table == [slots.names.index(var.name) if var.name in outputs else -1
                     for var in DRIVING_BEAM]
    assert slots.packing(("z", "zdot")) is slots.packing(("z", "zdot"))
    with pytest.raises(ValueError, match="not in consecutive slots"):
        slots.span(("z", "work_base"))


def test_the_model_description_still_lists_every_variable(instantiate, tmp_path):
    instantiate("DrivingBeam")          # the slave module is loaded
    cls = getattr(sys.modules[slave_module_name("DrivingBeam")], "DrivingBeam")
    slave = cls(instance_name="python", resources=str(tmp_path))
    assert not slave.vars               # an instance registers nothing with pythonfmu
    names = [v.get("name") for v in slave.to_xml().find("ModelVariables")]
    assert names == [var.name for var in DRIVING_BEAM]
    assert [v.get("name") for v in slave.to_xml().find("ModelVariables")] == names  # once


def test_instances_of_one_fmu_share_its_variables(instantiate):
    a, b = instantiate("PiezoBimorph"), instantiate("PiezoBimorph")
    assert a.variables is b.variables
    assert list(a.variables) == [var.name for var in PIEZO_BIMORPH]


def test_boolean_and_string_parameters_reach_the_fmu(instantiate):
    """One fmi2SetBoolean and one fmi2SetString carry them (with the Reals' one call); a
    refused set names its call and what the FMU logged."""
    beam = instantiate("DrivingBeam", model="euler_bernoulli", parameters_from="geometry",
                       base_excited=False, base_correction=False, damping_ratio=0.05)
    assert beam.get("model", "parameters_from", "base_excited", "base_correction",
                    "damping_ratio") == ["euler_bernoulli", "geometry", False, False, 0.05]
    with pytest.raises(FmuError, match=r"setString\(model\) failed: .*parameter model is "
                                       r"fixed"):
        beam.set(model="lumped")
    with pytest.raises(FmuError, match=r"setBoolean\(base_excited\) failed: .*parameter "
                                       r"base_excited is fixed"):
        beam.set(base_excited=True)
    assert beam.get("model", "base_excited") == ["euler_bernoulli", False]
