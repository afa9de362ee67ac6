"""Configuration loading and validation (``piezofmu.run.config``): every example loads; bad
sections, keys, types and values raise ConfigError naming the dotted key."""
from pathlib import Path

import pytest

from piezofmu.run.config import ConfigError, load_config, tomllib, validate
from piezofmu.run.wiring import build_models

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = sorted((ROOT / "examples").glob("*.toml"))
BOUNCE = ROOT / "examples" / "model1_bounce.toml"
CONTROLLED = ROOT / "tests" / "data" / "model2_resonance.toml"


def raw(path=BOUNCE) -> dict:
    return tomllib.loads(Path(path).read_text())


def toml_text(data: dict) -> str:
    """A minimal TOML writer for the flat two-level tables of a config."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        return repr(v)
    lines = []
    for section, table in data.items():
        lines.append(f"[{section}]")
        lines += [f"{key} = {value(v)}" for key, v in table.items()]
        lines.append("")
    return "\n".join(lines)


def load_raw(tmp_path, data) -> dict:
    path = tmp_path / "config.toml"
    path.write_text(toml_text(data))
    return load_config(path)


def test_examples_exist():
    assert {p.name for p in EXAMPLES} >= {"model1_bounce.toml", "model2_light_bimorph.toml",
                                          "model3_pluck.toml"}


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_each_example_loads(path):
    config = load_config(path)
    assert config["contact"]["mode"] in ("bounce", "controlled", "pluck")
    assert 0 < config["simulation"]["output_interval_s"] <= config["simulation"]["stop_time_s"]
    models = build_models(config)
    assert models["piezo"].model.effective_tip_mass > 0.0
    # defaults are filled in
    assert config["contact"]["stick_velocity_m_per_s"] == 1e-6
    assert "rod_length_m" in config["controller"]


def test_writer_round_trip(tmp_path):
    """The test's TOML writer reproduces the example (so the cases below start valid)."""
    assert load_raw(tmp_path, raw()) == load_config(BOUNCE)


def test_overrides_apply():
    config = load_config(BOUNCE, {"contact.restitution": 0.3, "excitation.frequency_hz": 5})
    assert config["contact"]["restitution"] == 0.3
    assert config["excitation"]["frequency_hz"] == 5.0
    assert isinstance(config["excitation"]["frequency_hz"], float)


def expect_error(fragment, path=BOUNCE, overrides=None):
    with pytest.raises(ConfigError) as caught:
        load_config(path, overrides)
    assert fragment in str(caught.value), str(caught.value)
    return str(caught.value)


def test_unknown_section(tmp_path):
    data = raw()
    data["bogus_section"] = {"x": 1.0}
    with pytest.raises(ConfigError, match="bogus_section"):
        load_raw(tmp_path, data)
    expect_error("another_section", overrides={"another_section.x": 1.0})


def test_unknown_key(tmp_path):
    data = raw()
    data["contact"]["bogus_key"] = 1.0
    with pytest.raises(ConfigError, match=r"contact\.bogus_key"):
        load_raw(tmp_path, data)
    expect_error("piezo.thickness_m", overrides={"piezo.thickness_m": 1e-3})  # driving only


@pytest.mark.parametrize("section, key", [("contact", "restitution"), ("contact", "mode"),
                                          ("excitation", "frequency_hz"),
                                          ("simulation", "stop_time_s"),
                                          ("initial", "voltage_v"),
                                          ("driving_beam", "damping_ratio"),
                                          ("driving_beam", "mass_kg"),
                                          ("piezo", "resistance_ohm")])
def test_missing_key(tmp_path, section, key):
    data = raw()
    del data[section][key]
    with pytest.raises(ConfigError) as caught:
        load_raw(tmp_path, data)
    assert f"{section}.{key}" in str(caught.value)


def test_missing_section(tmp_path):
    data = raw()
    del data["contact"]
    with pytest.raises(ConfigError, match="contact"):
        load_raw(tmp_path, data)
    data = raw()
    assert "controller" not in data    # optional: its defaults are filled in
    assert load_raw(tmp_path, data)["controller"]["rod_length_m"] == 1.0e-3


@pytest.mark.parametrize("dotted, value", [
    ("contact.restitution", "abc"),
    ("driving_beam.damping_ratio", True),          # a bool is not a number
    ("excitation.frequency_hz", [4.0]),
    ("driving_beam.base_excited", "yes"),          # a string is not a bool
    ("piezo.backward_coupling", 1),
    ("driving_beam.model", 3),
])
def test_wrong_type(dotted, value):
    expect_error(dotted, overrides={dotted: value})


@pytest.mark.parametrize("dotted, value", [
    ("driving_beam.damping_ratio", 1.0),           # [0, 1)
    ("piezo.damping_ratio", -0.01),
    ("contact.restitution", 1.5),                  # [0, 1]
    ("contact.restitution", -0.1),
    ("driving_beam.mass_kg", -0.001),
    ("driving_beam.mass_kg", 0.0),                 # open at 0
    ("piezo.resistance_ohm", -1.0),
    ("excitation.amplitude_m", -0.002),
    ("excitation.frequency_hz", 0.0),
    ("simulation.stop_time_s", float("nan")),
    ("contact.gap_m", float("inf")),
    ("contact.mode", "foo"),
    ("driving_beam.model", "timoshenko"),
    ("piezo.parameters_from", "guess"),
])
def test_value_out_of_range(dotted, value):
    expect_error(dotted, overrides={dotted: value})


def test_edges_of_ranges_accepted():
    config = load_config(BOUNCE, {"contact.restitution": 1.0, "driving_beam.damping_ratio": 0.0,
                                  "contact.gap_m": 0.0, "excitation.amplitude_m": 0.0})
    assert config["contact"]["restitution"] == 1.0
    assert load_config(BOUNCE, {"contact.restitution": 0.0})["contact"]["restitution"] == 0.0


def test_output_interval_longer_than_stop_time():
    expect_error("simulation.output_interval_s", overrides={"simulation.output_interval_s": 3.0})
    # equal is fine
    load_config(BOUNCE, {"simulation.output_interval_s": 2.0})


def test_geometry_piezo_needs_no_lumped_values():
    data = raw()
    assert data["piezo"]["parameters_from"] == "geometry"
    for key in ("mass_kg", "stiffness_n_per_m", "coupling_n_per_v", "capacitance_f"):
        assert key not in data["piezo"]
    config = validate(data)
    piezo = build_models(config)["piezo"].model
    # the mass comes from the geometry: (33/140)(2 rho_p t_p + rho_s t_s) b L
    p = config["piezo"]
    mass = 33 / 140 * (2 * p["piezo_density_kg_per_m3"] * p["piezo_thickness_m"]
                       + p["substrate_density_kg_per_m3"] * p["substrate_thickness_m"]) \
        * p["width_m"] * p["length_m"]
    assert piezo.effective_tip_mass == pytest.approx(mass, rel=1e-12)


def test_lumped_values_required_without_geometry():
    expect_error("piezo.mass_kg", overrides={"piezo.parameters_from": "values"})
    config = load_config(BOUNCE, {"piezo.parameters_from": "values", "piezo.mass_kg": 0.002,
                                  "piezo.stiffness_n_per_m": 1150.0,
                                  "piezo.coupling_n_per_v": -0.0023,
                                  "piezo.capacitance_f": 4.1e-8})
    assert build_models(config)["piezo"].model.effective_tip_mass == 0.002


def test_impossible_slider_crank_rejected_at_load():
    message = expect_error("rod_length", path=CONTROLLED,
                           overrides={"controller.rod_length_m": 0.5e-3,
                                      "controller.crank_radius_m": 1.0e-3})
    assert "crank_radius" in message
    # with an offset the rod must reach r + |e|
    expect_error("rod_length", path=CONTROLLED, overrides={"controller.crank_offset_m": 1e-4})
    # a rod longer than r + |e| closes
    load_config(CONTROLLED, {"controller.crank_offset_m": 1e-4, "controller.rod_length_m": 1.2e-3})


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[contact\nmode = 1\n")
    with pytest.raises(ConfigError, match="TOML"):
        load_config(bad)
