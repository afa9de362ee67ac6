"""The interface of each FMU, declared once: the slaves register these variables and
``build_fmu.py`` writes their units, ranges and descriptions into modelDescription.xml.

Inputs ``f_contact`` and ``impulse`` (semantics, FMI co-simulation):
  * ``f_contact`` (N) is a force on the tip, held constant over each doStep.
  * ``impulse`` (N s) is applied once, at the start of the next doStep: the tip velocity
    jumps by impulse / m_eff at the step's start time, and the input then reads 0 again.
    Setting it again arms another impulse; a master that wants none leaves it alone.
"""
import math
from dataclasses import dataclass

#: FMI min/max are inclusive: a parameter the code requires to be > 0 declares the smallest
#: positive double as its min, and one required to be < 1 the largest double below 1.
POSITIVE = math.ulp(0.0)
BELOW_ONE = math.nextafter(1.0, 0.0)


@dataclass(frozen=True)
class Var:
    """One FMU variable. ``kind`` is Real, Boolean or String; ``unit`` an SI unit or None."""

    name: str
    kind: str
    causality: str          # parameter, input, output, local
    description: str
    start: object = None
    unit: str | None = None
    min: float | None = None
    max: float | None = None
    variability: str | None = None  # default: fixed for parameters, continuous/discrete else

    @property
    def effective_variability(self) -> str:
        if self.variability:
            return self.variability
        if self.causality == "parameter":
            return "fixed"
        return "continuous" if self.kind == "Real" else "discrete"


def _p(name, start, unit, description, kind="Real", min=None, max=None):
    return Var(name, kind, "parameter", description, start, unit, min, max)


ERROR_FLAG = Var("error_flag", "Boolean", "local",
                 "True once the FMU rejected its parameters or failed; the binary then "
                 "reports fmi2Error", variability="discrete")

_STRUCTURE = [
    _p("model", "lumped", None, "Structural model: 'lumped' (Rayleigh, static tip-load "
       "shape) or 'euler_bernoulli' (first cantilever mode, mass normalised)", "String"),
    _p("parameters_from", "values", None, "'values': use mass, stiffness (and coupling, "
       "capacitance); 'geometry': compute them from the geometry and material parameters",
       "String"),
    _p("damping_ratio", 0.02, "1", "Modal (short-circuit) damping ratio, in [0, 1)", min=0.0,
       max=BELOW_ONE),
    _p("tip_mass", 0.0, "kg", "Point mass at the tip M_t (with parameters_from = 'values' "
       "it is part of the lumped mass)", min=0.0),
    _p("base_correction", True, None, "Lumped model: the base forcing carries Erturk and "
       "Inman's (2008) cantilever correction mu(M_t / m L) (False: a point mass on a spring)",
       "Boolean"),
]
_EXCITATION = [
    _p("base_amplitude", 0.0, "m", "Amplitude Q of the base motion zb = Q sin(2 pi f t)",
       min=0.0),
    _p("base_frequency", 0.0, "Hz", "Frequency f of the base motion", min=0.0),
]
# --- base motion from outside (issue 9) ---------------------------------------------------
#: external_base: the beam or controller integrates the input a_base instead of the sine.
_EXTERNAL_BASE = [
    _p("external_base", False, None, "True: the base follows the input a_base (integrated "
       "from z_base_start, zdot_base_start); False: the internal sine base_amplitude, "
       "base_frequency", "Boolean"),
    _p("z_base_start", 0.0, "m", "External base: base displacement at the start time"),
    _p("zdot_base_start", 0.0, "m/s", "External base: base velocity at the start time"),
    Var("a_base", "Real", "input", "External base: base acceleration, held over each doStep, "
        "or ramped with the first derivative set by fmi2SetRealInputDerivatives (that "
        "derivative applies to the next doStep only)", 0.0, "m/s2"),
]

_BEAM_INPUTS = [
    Var("f_contact", "Real", "input", "Contact force on the tip, positive upward, held over "
        "the step", 0.0, "N"),
    Var("impulse", "Real", "input", "Impulse on the tip, applied once at the start of the "
        "next doStep and then reset to 0", 0.0, "N.s"),
]
_BEAM_OUTPUTS = [
    Var("z", "Real", "output", "Absolute tip displacement", unit="m"),
    Var("zdot", "Real", "output", "Absolute tip velocity", unit="m/s"),
    Var("m_eff", "Real", "output", "Effective tip mass seen by an impulse at the tip",
        unit="kg"),
    Var("z_base", "Real", "output", "Base displacement the beam is driven with", unit="m"),
    Var("zdot_base", "Real", "output", "Base velocity the beam is driven with", unit="m/s"),
    Var("energy_stored", "Real", "output", "Kinetic (absolute frame), strain and electric "
        "energy", unit="J"),
    Var("energy_dissipated", "Real", "output", "Energy dissipated by structural damping "
        "since the start", unit="J"),
    Var("work_base", "Real", "output", "Work done by the base on the beam since the start",
        unit="J"),
    Var("work_contact", "Real", "output", "Work done by f_contact and impulses since the "
        "start", unit="J"),
]

DRIVING_BEAM = [
    ERROR_FLAG, *_STRUCTURE,
    _p("mass", 1.0e-3, "kg", "Lumped: equivalent tip mass m_eq (used when parameters_from "
       "= 'values'; for euler_bernoulli the beam mass is (m_eq - tip_mass) * 140/33)", min=POSITIVE),
    _p("stiffness", 10.0, "N/m", "Lumped: equivalent tip stiffness k_eq = 3 Y I / L^3",
       min=POSITIVE),
    _p("length", 0.05, "m", "Beam length L (parameters_from = 'geometry')", min=POSITIVE),
    _p("width", 0.01, "m", "Beam width b", min=POSITIVE),
    _p("thickness", 5.0e-4, "m", "Beam thickness t", min=POSITIVE),
    _p("density", 1200.0, "kg/m3", "Density rho", min=POSITIVE),
    _p("youngs_modulus", 2.5e9, "Pa", "Young's modulus Y", min=POSITIVE),
    _p("base_excited", True, None, "True: the clamp moves with the base motion", "Boolean"),
    *_EXCITATION,
    *_EXTERNAL_BASE,
    _p("z_start", 0.0, "m", "Initial absolute tip displacement"),
    _p("zdot_start", 0.0, "m/s", "Initial absolute tip velocity"),
    *_BEAM_INPUTS, *_BEAM_OUTPUTS,
]

PIEZO_BIMORPH = [
    ERROR_FLAG, *_STRUCTURE,
    _p("mass", 5.0e-3, "kg", "Lumped: equivalent tip mass m_eq (parameters_from = 'values')",
       min=POSITIVE),
    _p("stiffness", 2.0e3, "N/m", "Lumped: equivalent tip stiffness k_eq", min=POSITIVE),
    _p("coupling", -2.0e-4, "N/V", "Lumped: electromechanical coupling theta for the tip "
       "coordinate (mapped to the mode for euler_bernoulli)"),
    _p("capacitance", 20.0e-9, "F", "Lumped: capacitance C_p of the series bimorph", min=POSITIVE),
    _p("resistance", 1.0e5, "Ohm", "Load resistance R", min=POSITIVE),
    _p("length", 0.0508, "m", "Bimorph length L (parameters_from = 'geometry')", min=POSITIVE),
    _p("width", 0.0318, "m", "Bimorph width b", min=POSITIVE),
    _p("piezo_thickness", 2.6e-4, "m", "Thickness t_p of each piezo layer", min=POSITIVE),
    _p("substrate_thickness", 1.4e-4, "m", "Substrate thickness t_s", min=POSITIVE),
    _p("piezo_density", 7800.0, "kg/m3", "Piezo density rho_p", min=POSITIVE),
    _p("substrate_density", 9000.0, "kg/m3", "Substrate density rho_s", min=POSITIVE),
    _p("piezo_youngs_modulus", 66.0e9, "Pa", "Piezo Young's modulus Y_p (1/s11E)", min=POSITIVE),
    _p("substrate_youngs_modulus", 105.0e9, "Pa", "Substrate Young's modulus Y_s", min=POSITIVE),
    _p("d31", -190.0e-12, "m/V", "Piezoelectric strain constant d31"),
    _p("permittivity_t", 1500 * 8.854187817e-12 + 190e-12**2 * 66e9, "F/m", "Permittivity eps33 at constant "
       "stress (eps33S = eps33T - d31^2 Y_p)", min=POSITIVE),
    _p("base_excited", False, None, "True: directly excited (the clamp moves with the base); "
       "False: fixed base (models I-III)", "Boolean"),
    _p("backward_coupling", True, None, "True: the voltage acts back on the mechanics "
       "(theta v term)", "Boolean"),
    *_EXCITATION,
    *_EXTERNAL_BASE,
    _p("z_start", 0.0, "m", "Initial absolute tip displacement"),
    _p("zdot_start", 0.0, "m/s", "Initial absolute tip velocity"),
    _p("voltage_start", 0.0, "V", "Initial voltage across the load"),
    *_BEAM_INPUTS, *_BEAM_OUTPUTS,
    Var("voltage", "Real", "output", "Voltage across the load resistance", unit="V"),
    Var("power", "Real", "output", "Instantaneous harvested power v^2 / R", unit="W"),
    Var("energy", "Real", "output", "Energy harvested in the load since the start", unit="J"),
]

IMPACT_CONTROLLER = [
    ERROR_FLAG,
    _p("pinion_radius", 2.0e-3 / 1.5707963267948966, "m", "Pinion radius r_p (rack moves "
       "with the base)", min=POSITIVE),
    _p("crank_radius", 1.0e-3, "m", "Crank radius r", min=POSITIVE),
    _p("rod_length", 1.0e-3, "m", "Connecting rod length l (>= r + |e|)", min=POSITIVE),
    _p("crank_offset", 0.0, "m", "Offset e of the slider line from the crank centre"),
    _p("crank_angle_at_rest", -1.5707963267948966, "rad", "Crank angle at zero base "
       "displacement"),
    _p("lever_gain", 2.0, "1", "Gain G of the lever between slider and piezo beam", min=POSITIVE),
    _p("engage_offset", 3.0e-3, "m", "Longitudinal offset from which the tips overlap"),
    Var("z_base", "Real", "input", "Base displacement driving the rack (external_base = "
        "false)", 0.0, "m"),
    *_EXTERNAL_BASE,
    Var("x", "Real", "output", "Longitudinal offset of the piezo beam", unit="m"),
    Var("engaged", "Boolean", "output", "True while the tips overlap (x >= engage_offset)"),
]

_TIP_INPUTS = ("z_lower", "zdot_lower", "z_upper", "zdot_upper")

CONTACT_FORCE = [
    ERROR_FLAG,
    # FMI 2.0 base-unit exponents are integers: N/m^n (n = exponent, 1.5 by default) has
    # none, so its unit is declared by name only (no BaseUnit).
    _p("stiffness", 1.0e8, "N/m^n", "Contact stiffness k_c in N/m^n (n = exponent): N/m^1.5 "
       "for Hertz, N/m for a linear spring", min=POSITIVE),
    _p("exponent", 1.5, "1", "Exponent n of the force law F = k_c d^n (1 + chi d'): 1.5 "
       "Hertz, 1 linear; >= 1", min=1.0),
    _p("restitution", 0.6, "1", "Coefficient of restitution e in (0, 1] of a free collision; "
       "sets the hysteresis damping chi = alpha(e) / u0 (exact Hunt-Crossley relation)",
       min=POSITIVE, max=1.0),
    _p("rest_gap", 1.0e-3, "m", "Gap at rest: the lower tip rests this far below the upper "
       "tip; penetration d = z_lower - z_upper - rest_gap", min=0.0),
    _p("min_approach_speed", 1.0e-3, "m/s", "Floor of the approach speed u0 latched at "
       "contact onset (bounds the damping of grazing contacts)", min=POSITIVE),
    _p("extrapolate_inputs", True, None, "True: z is extrapolated with zdot from the time "
       "the tip inputs were set (outputs after a doStep are those at its end, see "
       "output_lead); False: the outputs are a function of the inputs alone", "Boolean"),
    _p("output_lead", 0.5, "1", "With extrapolate_inputs, the forces are those anticipated "
       "output_lead communication steps (the last doStep's length) after the FMU's time: "
       "0.5 gives the midpoint of a next step of equal length, the force a master holding "
       "its inputs over that step should apply; 0: the force at the FMU's time", min=0.0),
    Var("z_lower", "Real", "input", "Absolute displacement of the lower (driving) tip", 0.0,
        "m"),
    Var("zdot_lower", "Real", "input", "Absolute velocity of the lower (driving) tip", 0.0,
        "m/s"),
    Var("z_upper", "Real", "input", "Absolute displacement of the upper (piezo) tip", 0.0,
        "m"),
    Var("zdot_upper", "Real", "input", "Absolute velocity of the upper (piezo) tip", 0.0,
        "m/s"),
    Var("engaged", "Boolean", "input", "Contact possible (the impact controller's gate); "
        "true when left unconnected", True),
    Var("f_lower", "Real", "output", "Contact force on the lower tip, positive upward (-F)",
        unit="N"),
    Var("f_upper", "Real", "output", "Contact force on the upper tip, positive upward (+F)",
        unit="N"),
    Var("penetration", "Real", "output", "Penetration d = z_lower - z_upper - rest_gap "
        "(> 0: the tips overlap) at the FMU's time", unit="m"),
    Var("penetration_rate", "Real", "output", "Penetration rate d' = zdot_lower - zdot_upper",
        unit="m/s"),
]

# --- BaseExcitation (issue 9): the base motion as an FMU of its own -----------------------
BASE_EXCITATION = [
    ERROR_FLAG,
    _p("kind", "sine", None, "Base motion: 'sine', 'chirp', 'record' or 'random'", "String"),
    _p("amplitude", 0.0, "m", "sine: amplitude Q; chirp with constant = 'displacement': "
       "displacement amplitude", min=0.0),
    _p("frequency", 0.0, "Hz", "sine: frequency f", min=0.0),
    _p("start_hz", 1.0, "Hz", "chirp: instantaneous frequency at t = 0", min=POSITIVE),
    _p("stop_hz", 10.0, "Hz", "chirp: instantaneous frequency at t = duration (then held)",
       min=POSITIVE),
    _p("duration", 1.0, "s", "chirp: sweep duration; random: length of the synthesized "
       "record", min=POSITIVE),
    _p("sweep", "linear", None, "chirp: 'linear' or 'log' (logarithmic) sweep", "String"),
    _p("constant", "displacement", None, "chirp: 'displacement' (amplitude held) or "
       "'acceleration' (acceleration amplitude held)", "String"),
    _p("acceleration", 0.0, "m/s2", "chirp with constant = 'acceleration': acceleration "
       "amplitude", min=0.0),
    _p("record_file", "", None, "record: CSV file (header row; '#' comment lines) of time "
       "(s) and acceleration (m/s^2)", "String"),
    _p("time_column", "time", None, "record: header (or 0-based index) of the time column",
       "String"),
    _p("acceleration_column", "acceleration", None, "record: header (or 0-based index) of "
       "the acceleration column", "String"),
    _p("scale", 1.0, "1", "record: factor on the acceleration samples"),
    _p("psd", 0.0, "m2/s3", "random: one-sided acceleration PSD in the band, (m/s^2)^2/Hz",
       min=POSITIVE),
    _p("band_lo", 0.0, "Hz", "random: lower band edge", min=0.0),
    _p("band_hi", 0.0, "Hz", "random: upper band edge (> band_lo)", min=0.0),
    _p("seed", 0.0, "1", "random: seed of the generator (a whole number)", min=0.0),
    Var("a_base", "Real", "output", "Base acceleration (its time derivative: "
        "fmi2GetRealOutputDerivatives, order 1)", unit="m/s2"),
    Var("zdot_base", "Real", "output", "Base velocity", unit="m/s"),
    Var("z_base", "Real", "output", "Base displacement", unit="m"),
    Var("frequency_now", "Real", "output", "Instantaneous frequency (sine, chirp; 0 for "
        "record and random)", unit="Hz"),
    Var("next_breakpoint", "Real", "output", "Next time (s) where the acceleration's rate "
        "jumps (record samples, end of a chirp); a first-order hold that ends its steps "
        "there is exact for a record; 1e300 when there is none", unit="s"),
]

#: Inputs that take a first derivative (fmi2SetRealInputDerivatives): canInterpolateInputs.
INTERPOLATED_INPUTS = {"DrivingBeam": ("a_base",), "PiezoBimorph": ("a_base",),
                       "ImpactController": ("a_base",)}
#: Outputs whose first derivative fmi2GetRealOutputDerivatives gives (name -> the output
#: that is that derivative, or None for one computed): maxOutputDerivativeOrder = 1.
OUTPUT_DERIVATIVES = {"BaseExcitation": {"z_base": "zdot_base", "zdot_base": "a_base",
                                         "a_base": None}}
#: The beams give every derivative of z and zdot up to this order, exact from their state
#: (a master predicts the gap's zero from them): maxOutputDerivativeOrder. 7: a choice
#: (the prediction's bound gains little beyond; the channel carries orders up to 14).
BEAM_DERIVATIVE_ORDER = 7
BEAM_OUTPUT_DERIVATIVES = ("z", "zdot")
#: maxOutputDerivativeOrder of each FMU that gives output derivatives.
OUTPUT_DERIVATIVE_ORDER = {"BaseExcitation": 1, "DrivingBeam": BEAM_DERIVATIVE_ORDER,
                           "PiezoBimorph": BEAM_DERIVATIVE_ORDER}

FMUS = {"DrivingBeam": DRIVING_BEAM, "PiezoBimorph": PIEZO_BIMORPH,
        "ImpactController": IMPACT_CONTROLLER, "ContactForce": CONTACT_FORCE,
        "BaseExcitation": BASE_EXCITATION}

#: Direct feedthrough, output -> the inputs it depends on at the same instant. The beams
#: have none (their outputs at a communication point depend on the state; the inputs act
#: over the next step).
FEEDTHROUGH = {
    "ImpactController": {"x": ("z_base",), "engaged": ("z_base",)},
    "ContactForce": {"f_lower": (*_TIP_INPUTS, "engaged"), "f_upper": (*_TIP_INPUTS, "engaged"),
                     "penetration": _TIP_INPUTS,    # zdot: extrapolation of stale inputs
                     "penetration_rate": ("zdot_lower", "zdot_upper")},
}

#: z_base, zdot_base: the base motion itself (base_excited says whether the clamp follows it)
_BEAM_START = {"z": ("z_start",), "zdot": ("zdot_start",),
               "z_base": ("base_amplitude", "base_frequency", "external_base", "z_base_start"),
               "zdot_base": ("base_amplitude", "base_frequency", "external_base",
                             "zdot_base_start"),
               "energy_dissipated": (), "work_base": (), "work_contact": ()}

#: InitialUnknowns: output -> the parameters and inputs it depends on at the end of
#: initialization (the start values, since nothing has moved yet). An output not listed
#: (m_eff, energy_stored, the controller's and the contact's forces) depends on all of
#: them: FMI 2.0's meaning of an Unknown without a dependencies attribute.
INITIAL_DEPENDENCIES = {
    "DrivingBeam": _BEAM_START,
    "PiezoBimorph": {**_BEAM_START, "voltage": ("voltage_start",),
                     "power": ("voltage_start", "resistance"), "energy": ()},
    "ContactForce": {"penetration": ("z_lower", "z_upper", "rest_gap"),
                     "penetration_rate": ("zdot_lower", "zdot_upper")},
}

#: Unit definitions for modelDescription.xml: name -> SI base-unit exponents.
UNITS = {
    "m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "kg": {"kg": 1}, "N": {"kg": 1, "m": 1, "s": -2},
    "N.s": {"kg": 1, "m": 1, "s": -1}, "N/m": {"kg": 1, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2},
    "W": {"kg": 1, "m": 2, "s": -3}, "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2}, "F": {"kg": -1, "m": -2, "s": 4, "A": 2},
    "N/V": {"s": 1, "A": 1, "m": -1}, "m/V": {"kg": -1, "m": -1, "s": 3, "A": 1},
    "F/m": {"kg": -1, "m": -3, "s": 4, "A": 2}, "Pa": {"kg": 1, "m": -1, "s": -2},
    "kg/m3": {"kg": 1, "m": -3}, "Hz": {"s": -1}, "rad": {"rad": 1}, "1": {},
    "s": {"s": 1}, "m/s2": {"m": 1, "s": -2}, "m2/s3": {"m": 2, "s": -3},
    "N/m^n": None,    # no SI base-unit form (non-integer exponent): name only
}
