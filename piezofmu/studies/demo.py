"""``piezofmu demo``: the controlled-impact harvester, the same harvester without the
controller, and the directly excited bimorph, at the config's frequency; a table and plots."""
from pathlib import Path

import numpy as np


from . import direct
from ..run import figures as plots
from ..run.config import load_config
from ..run.wiring import fmu_parameters
from ..packaging.cache import ensure_fmus
from ..run.simulation import simulate

DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "examples" / "model2_low_frequency.toml"
SPAN = (0.85, 0.92, 1.0, 1.08, 1.15)   # frequencies of the power curve, times the config's


def _direct(fmu_dir, config, frequency, optimal=False):
    """The config's bimorph on the shaker, on its configured load or (``optimal``) on its
    optimal load R_opt (closed form): the fair baseline."""
    piezo = fmu_parameters(config)["piezo"]
    keep = {k: v for k, v in piezo.items()
            if k not in ("base_amplitude", "base_frequency", "z_start", "zdot_start",
                         "voltage_start", "base_excited", "resistance")}
    amplitude = config["excitation"]["amplitude_m"]
    load = (direct.optimal_resistance(frequency, amplitude, keep) if optimal
            else config["piezo"]["resistance_ohm"])
    return direct.run(fmu_dir / "PiezoBimorph.fmu", frequency, amplitude, load,
                      parameters=keep)


def _sections(config_path) -> set:
    from ..run.config import tomllib
    return set(tomllib.loads(Path(config_path).read_text()))


def _direct_external(fmu_dir, config, settle):
    """The directly excited bimorph under the config's BaseExcitation motion."""
    params = fmu_parameters(config)
    piezo = {k: v for k, v in params["piezo"].items()
             if k not in ("z_start", "zdot_start", "voltage_start", "base_excited")}
    r = direct.run_with_excitation(fmu_dir, params["excitation"], piezo,
                                   config["simulation"]["stop_time_s"],
                                   config["simulation"]["max_step_s"], settle)
    steady = r["series"]["time"] >= settle       # the same window as the average
    return {"average_power_w": r["average_power_w"],
            "voltage_amplitude_v": float(np.max(np.abs(r["series"]["voltage"][steady])))}


def run(out_dir, config_path=DEFAULT_CONFIG, overrides=None, progress=None, echo=print):
    """Run the demo; returns the table rows (dicts) and writes the plots into ``out_dir``.

    With an excitation kind other than sine the three cases run under that motion (the
    directly excited bimorph too, through BaseExcitation) and the frequency curve and the
    impact map, which need one frequency, are left out.
    """
    out = Path(out_dir)
    overrides = dict(overrides or {})
    given = load_config(config_path, overrides)["contact"]["mode"]
    if given != "controlled" and "contact.mode" not in overrides:
        echo(f"{config_path}: contact.mode = {given}; the demo runs this harvester with the "
             "impact controller (contact.mode = controlled, the [controller] section"
             f"{'' if 'controller' in _sections(config_path) else ' defaults'}) and "
             "without it (bounce)")
    overrides.setdefault("contact.mode", "controlled")
    controlled_cfg = load_config(config_path, overrides)
    bounce_cfg = load_config(config_path, {**overrides, "contact.mode": "bounce"})
    fmu_dir = ensure_fmus()
    kind = controlled_cfg["excitation"]["kind"]
    f0 = controlled_cfg["excitation"]["frequency_hz"]
    settle = 0.5 * controlled_cfg["simulation"]["stop_time_s"]

    controlled = simulate(controlled_cfg, out / "controlled", fmu_dir, progress, "controlled")
    bounce = simulate(bounce_cfg, out / "uncontrolled", fmu_dir, progress, "uncontrolled")
    directly = (_direct(fmu_dir, controlled_cfg, f0) if kind == "sine"
                else _direct_external(fmu_dir, controlled_cfg, settle))
    best = (_direct(fmu_dir, controlled_cfg, f0, optimal=True) if kind == "sine" else None)

    def peak(result):
        """Largest |v| (V) in the steady window t >= settle, as the average power."""
        return result.peak_voltage_after(settle)

    table = [
        {"case": "controlled impact", "average_power_w": controlled.average_power_after(settle),
         "peak_voltage_v": peak(controlled), "impacts": controlled.summary["impacts"]},
        {"case": "impact, no controller", "average_power_w": bounce.average_power_after(settle),
         "peak_voltage_v": peak(bounce), "impacts": bounce.summary["impacts"]},
        {"case": "directly excited bimorph", "average_power_w": directly["average_power_w"],
         "peak_voltage_v": directly["voltage_amplitude_v"], "impacts": 0},
    ]
    if best is not None:     # the fair baseline: the same bimorph on its optimal load
        table.append({"case": f"  on R_opt = {best['resistance_ohm'] / 1e3:.4g} kOhm",
                      "average_power_w": best["average_power_w"],
                      "peak_voltage_v": best["voltage_amplitude_v"], "impacts": 0})
    if kind == "sine":
        echo(f"at {f0:g} Hz, base amplitude {controlled_cfg['excitation']['amplitude_m'] * 1e3:g}"
             f" mm (average power and peak voltage over the second half of {2 * settle:g} s):")
    else:
        echo(f"base motion: excitation.kind = {kind!r} (average power and peak voltage over "
             f"the second half of {2 * settle:g} s):")
    echo(f"{'case':<26}{'avg power (W)':>15}{'peak voltage (V)':>18}{'impacts':>9}")
    for row in table:
        echo(f"{row['case']:<26}{row['average_power_w']:>15.4g}{row['peak_voltage_v']:>18.4g}"
             f"{row['impacts']:>9d}")
    for warning in dict.fromkeys(controlled.summary["warnings"] + bounce.summary["warnings"]):
        echo(f"note: {warning}")

    figures = out / "figures"
    plots.tip_displacements({"controlled impact": controlled, "no controller": bounce}, figures)
    plots.voltage_power({"controlled impact": controlled, "no controller": bounce}, figures)
    plots.phase_portrait(controlled, figures, label="controlled impact")
    if kind != "sine":
        echo(f"figures in {figures}")
        return table
    plots.impact_map(controlled, f0, figures, label=f"controlled impact at {f0:g} Hz")
    curves = {"controlled impact": ([], []), "no controller": ([], []),
              "directly excited": ([], [])}
    stop = 0.5 * controlled_cfg["simulation"]["stop_time_s"]   # shorter runs for the curve
    for factor in SPAN:
        f = f0 * factor
        shifted = {**overrides, "excitation.frequency_hz": f, "simulation.stop_time_s": stop}
        for label, mode in (("controlled impact", "controlled"), ("no controller", "bounce")):
            r = simulate(load_config(config_path, {**shifted, "contact.mode": mode}), None,
                         fmu_dir, progress, f"{label} {f:.3g} Hz")
            curves[label][0].append(f)
            curves[label][1].append(r.average_power_after(0.5 * stop))
        curves["directly excited"][0].append(f)
        curves["directly excited"][1].append(_direct(fmu_dir, controlled_cfg, f)["average_power_w"])
    plots.power_versus_frequency(curves, figures)
    echo(f"figures in {figures}")
    return table
