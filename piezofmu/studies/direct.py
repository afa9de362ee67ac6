"""The directly excited bimorph: the PiezoBimorph FMU alone, its clamp on the shaker.

Runs the FMU with fmpy's own ``simulate_fmu`` and reports the steady-state voltage and
power; the baseline that impact-driven harvesting is compared with.
"""
import math
from pathlib import Path

import numpy as np
from fmpy import simulate_fmu

from ..cosim.instance import FmuInstance
from ..cosim.master import to_breakpoint
from ..run.signals import Interrupted, StopRequested, stop_signals


def run(fmu_path, frequency_hz: float, amplitude_m: float, resistance_ohm: float,
        periods: int = 40, samples_per_period: int = 200, parameters: dict | None = None):
    """Simulate ``periods`` excitation periods; returns a dict with the last ten periods'
    voltage amplitude (V), peak power (W) and average power (W), and their record
    (``time`` in s, ``voltage`` in V: numpy arrays). SIGINT/SIGTERM stop it between
    communication steps (``run.signals.stop_signals``) and raise ``Interrupted``."""
    start = {"parameters_from": "geometry", "base_excited": True,
             "base_amplitude": amplitude_m, "base_frequency": frequency_hz,
             "resistance": resistance_ohm, **(parameters or {})}
    period = 1.0 / frequency_hz
    stopped = []

    def go_on(time, recorder):      # fmpy calls it after each step; False ends the run
        try:
            check(time)
        except StopRequested as stop:
            stopped.append(stop)
        return not stopped

    with stop_signals() as check:
        result = simulate_fmu(str(fmu_path), start_time=0.0, stop_time=periods * period,
                              output_interval=period / samples_per_period, start_values=start,
                              output=["voltage", "power", "energy"], step_finished=go_on)
    if stopped:
        raise Interrupted(f"directly excited bimorph at {frequency_hz:g} Hz {stopped[0]}")
    last = result["time"] >= (periods - 10) * period - 1e-12
    t, v, e = result["time"][last], result["voltage"][last], result["energy"][last]
    return {"frequency_hz": frequency_hz, "amplitude_m": amplitude_m,
            "resistance_ohm": resistance_ohm,
            "voltage_amplitude_v": float(np.max(np.abs(v))),
            "peak_power_w": float(np.max(result["power"][last])),
            "average_power_w": float((e[-1] - e[0]) / (t[-1] - t[0])),
            "time": t, "voltage": v}


def describe(r: dict) -> str:
    return (f"directly excited bimorph at {r['frequency_hz']:g} Hz, Q = "
            f"{r['amplitude_m'] * 1e3:g} mm, R = {r['resistance_ohm'] / 1e3:.4g} kOhm: "
            f"voltage amplitude {r['voltage_amplitude_v']:.4g} V, peak power "
            f"{r['peak_power_w']:.4g} W, average power {r['average_power_w']:.4g} W")


def _bimorph(parameters: dict | None = None):
    from ..fmi.beam_slave import piezo_model_from
    from ..fmi.variables import PIEZO_BIMORPH
    values = {v.name: v.start for v in PIEZO_BIMORPH if v.causality == "parameter"}
    values.update({"parameters_from": "geometry", **(parameters or {}), "base_excited": True})
    return piezo_model_from(values)


def natural_frequency_hz(parameters: dict | None = None) -> float:
    """Short-circuit natural frequency of the default (reference) bimorph, from physics."""
    return _bimorph(parameters).natural_frequency / (2 * math.pi)


def optimal_resistance(frequency_hz: float, amplitude_m: float,
                       parameters: dict | None = None) -> float:
    """R_opt (ohm) of the default (reference) bimorph on the shaker, closed form
    (``physics.HarmonicLoad``): the fair load to compare with."""
    from ..physics import HarmonicLoad
    return HarmonicLoad(_bimorph(parameters), 2 * math.pi * frequency_hz,
                        amplitude_m).optimal_resistance


def run_with_excitation(fmu_dir, excitation: dict, piezo: dict, stop_time: float,
                        max_step: float, settle: float = 0.0) -> dict:
    """The directly excited bimorph under a BaseExcitation motion (``excitation``: its FMU
    parameters), coupled as the orchestrator couples it: a first-order hold of a_base with
    its output derivative, steps ending at the motion's breakpoints (the master's rule,
    ``cosim.master.to_breakpoint``). ``piezo``: PiezoBimorph parameters (base_excited and
    external_base are set here). Returns the average power (W) after ``settle`` (s), the
    peak voltage (V) over the whole run and the time series (time, voltage, energy,
    frequency_now). SIGINT/SIGTERM stop it between steps and raise ``Interrupted``."""
    try:
        with stop_signals() as check:
            return _run_with_excitation(Path(fmu_dir), excitation, piezo, stop_time,
                                        max_step, settle, check)
    except StopRequested as stop:
        raise Interrupted(f"directly excited bimorph under the base motion {stop}") from None


def _run_with_excitation(fmu_dir, excitation, piezo, stop_time, max_step, settle, check):
    source = FmuInstance(fmu_dir / "BaseExcitation.fmu", "excitation", excitation)
    beam = None
    try:
        zb, zbd = source.get("z_base", "zdot_base")
        beam = FmuInstance(fmu_dir / "PiezoBimorph.fmu", "direct",
                           {**piezo, "base_excited": True, "external_base": True,
                            "z_base_start": zb, "zdot_base_start": zbd,
                            "z_start": zb, "zdot_start": zbd})
        rows = [(0.0, beam.get("voltage"), beam.get("energy"), source.get("frequency_now"))]
        t, lengths = 0.0, []
        while t < stop_time - 1e-12:
            check(t)
            h, lengths = to_breakpoint(min(max_step, stop_time - t),
                                       source.get("next_breakpoint") - t, lengths)
            beam.set(a_base=source.get("a_base"))
            beam.set_derivative("a_base", source.get_derivative("a_base"))
            beam.step(h)
            source.step(h)
            t += h
            rows.append((t, beam.get("voltage"), beam.get("energy"),
                         source.get("frequency_now")))
    finally:
        for instance in (beam, source):
            if instance is not None:
                instance.close()
    series = np.array(rows)
    after = series[series[:, 0] >= settle]
    span = after[-1, 0] - after[0, 0]
    return {"average_power_w": float((after[-1, 2] - after[0, 2]) / span) if span > 0 else 0.0,
            "peak_voltage_v": float(np.max(np.abs(series[:, 1]))),
            "series": {"time": series[:, 0], "voltage": series[:, 1], "energy": series[:, 2],
                       "frequency_hz": series[:, 3]}}
