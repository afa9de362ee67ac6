"""The harvester wiring: config sections -> FMU parameters, and the physics models they give.

This is the default wiring of the general master (``cosim.master``): two beam FMUs that
follow the contact interface, and the impact controller in ``controlled`` mode.
"""
from .. import physics
from . import excitation

_BEAM_KEYS = {"model": "model", "parameters_from": "parameters_from", "mass_kg": "mass",
              "stiffness_n_per_m": "stiffness", "damping_ratio": "damping_ratio",
              "length_m": "length", "width_m": "width", "base_excited": "base_excited",
              "tip_mass_kg": "tip_mass", "base_correction": "base_correction"}
DRIVING_KEYS = {**_BEAM_KEYS, "thickness_m": "thickness", "density_kg_per_m3": "density",
                "youngs_modulus_pa": "youngs_modulus"}
PIEZO_KEYS = {**_BEAM_KEYS, "coupling_n_per_v": "coupling", "capacitance_f": "capacitance",
              "resistance_ohm": "resistance", "backward_coupling": "backward_coupling",
              "piezo_thickness_m": "piezo_thickness",
              "substrate_thickness_m": "substrate_thickness",
              "piezo_density_kg_per_m3": "piezo_density",
              "substrate_density_kg_per_m3": "substrate_density",
              "piezo_youngs_modulus_pa": "piezo_youngs_modulus",
              "substrate_youngs_modulus_pa": "substrate_youngs_modulus",
              "d31_m_per_v": "d31", "permittivity_t_f_per_m": "permittivity_t"}
CONTROLLER_KEYS = {"pinion_radius_m": "pinion_radius", "crank_radius_m": "crank_radius",
                   "rod_length_m": "rod_length", "crank_offset_m": "crank_offset",
                   "crank_angle_at_rest_rad": "crank_angle_at_rest",
                   "lever_gain": "lever_gain", "engage_offset_m": "engage_offset"}


def fmu_parameters(config: dict) -> dict:
    """{'driving': {...}, 'piezo': {...}, 'controller': {...}} FMU start values."""
    exc, ini = config["excitation"], config["initial"]
    if excitation.is_external(config):   # BaseExcitation drives a_base (simulation.py)
        base = {"base_amplitude": 0.0, "base_frequency": 0.0, "external_base": True}
    else:
        base = {"base_amplitude": exc["amplitude_m"], "base_frequency": exc["frequency_hz"]}
    driving = {DRIVING_KEYS[k]: v for k, v in config["driving_beam"].items()}
    driving.update(base, z_start=ini["driving_z_m"], zdot_start=ini["driving_zdot_m_per_s"])
    piezo = {PIEZO_KEYS[k]: v for k, v in config["piezo"].items()}
    piezo.update(base, z_start=ini["piezo_z_m"], zdot_start=ini["piezo_zdot_m_per_s"],
                 voltage_start=ini["voltage_v"])
    controller = {CONTROLLER_KEYS[k]: v for k, v in config["controller"].items()}
    params = {"driving": driving, "piezo": piezo, "controller": controller}
    if excitation.is_external(config):
        controller["external_base"] = True
        params["excitation"] = excitation.fmu_parameters(exc)
    return params


def structural_models(config: dict) -> dict:
    """{'driving', 'piezo'}: the beams' StructuralModels (natural frequency, tip mass) of a
    config, without the subsystems' stepping machinery that ``build_models`` makes
    (~2 ms each)."""
    return _structural(fmu_parameters(config))


def _structural(params: dict) -> dict:
    from ..fmi.beam_slave import driving_model_from, piezo_model_from
    return {"driving": driving_model_from(params["driving"]),
            "piezo": piezo_model_from(params["piezo"])}


def checked_models(config: dict) -> dict:
    """What ``load_config`` checks a config's physics with (each constructor raises
    ValueError for a value out of its range): the ``structural_models``, the beams' 'base'
    motion generator and the 'controller' SliderCrank, without the beams' stepping
    machinery."""
    from ..fmi.beam_slave import base_from
    params = fmu_parameters(config)
    return {**_structural(params), "base": base_from(params["driving"]),
            "controller": _slider_crank(params["controller"])}


def _slider_crank(values: dict) -> physics.SliderCrank:
    return physics.SliderCrank(**{k: values[k] for k in CONTROLLER_KEYS.values()})


def build_models(config: dict) -> dict:
    """The physics objects of a config (the same factories the FMUs use)."""
    from ..fmi.beam_slave import driving_beam_from, piezo_bimorph_from
    params = fmu_parameters(config)
    return {"driving": driving_beam_from(params["driving"]),
            "piezo": piezo_bimorph_from(params["piezo"]),
            "controller": _slider_crank(params["controller"])}
