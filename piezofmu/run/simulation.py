"""``simulate(config)``: run the harvester of a config through its FMUs on fmpy."""
import csv
import json
import math
import sys
from dataclasses import asdict
from pathlib import Path

from . import phases
from ..packaging.cache import ensure_fmus
from .config import load_config
from .result import Result, columns, impact_array, phase_array
from ..cosim.instance import FmuError, FmuInstance
from ..cosim.master import Master, Settings
from ..cosim.record import Recorder
from .wiring import build_models, fmu_parameters


PROBES = {"driving.z": ("driving", "z"), "driving.zdot": ("driving", "zdot"),
          "piezo.z": ("piezo", "z"), "piezo.zdot": ("piezo", "zdot"),
          "piezo.voltage": ("piezo", "voltage"), "piezo.power": ("piezo", "power"),
          "piezo.energy": ("piezo", "energy"), "controller.x": ("controller", "x"),
          "controller.engaged": ("controller", "engaged")}
LEDGER = ("work_base", "work_contact", "energy_dissipated", "energy_stored")


class _Progress:
    """A tqdm bar over simulated time, shown only after a second of wall time."""

    def __init__(self, enabled, start: float, stop: float, label: str):
        self.bar = None
        if enabled is None:
            enabled = sys.stderr.isatty()
        if enabled:
            from tqdm import tqdm
            self.bar = tqdm(total=stop - start, delay=1.0, desc=label, unit="s sim",
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.3g}/{total:.3g} "
                                       "s [{elapsed}<{remaining}]")
        self.start, self.done = start, 0.0

    def __call__(self, time: float):
        if self.bar is not None and time - self.start - self.done > 1e-3 * self.bar.total:
            self.bar.update(time - self.start - self.done)
            self.done = time - self.start

    def close(self):
        if self.bar is not None:
            self.bar.close()


def simulate(config, out_dir=None, fmu_dir=None, progress=None, label="simulate") -> Result:
    """Run a config (dict from ``load_config`` or a path to a TOML file).

    Writes timeseries.csv, impacts.csv, phases.csv and summary.json to ``out_dir`` when
    given. ``progress``: a progress bar (None: when stderr is a terminal). An FMU error ends the run; what was simulated until then is kept and written,
    and ``Result.error`` says why.
    """
    if not isinstance(config, dict):
        config = load_config(config)
    fmu_dir = ensure_fmus(fmu_dir)
    params = fmu_parameters(config)
    c, sim = config["contact"], config["simulation"]
    instances = {}
    try:
        external = "excitation" in params
        if external:   # BaseExcitation drives the beams and the controller (a_base)
            instances["excitation"] = FmuInstance(fmu_dir / "BaseExcitation.fmu", "excitation",
                                                  params["excitation"])
            zb, zbd = instances["excitation"].get("z_base", "zdot_base")
            for key in ("driving", "piezo", "controller"):
                params[key].update(z_base_start=zb, zdot_base_start=zbd)
        for key, fmu in (("driving", "DrivingBeam"), ("piezo", "PiezoBimorph"),
                         ("controller", "ImpactController")):
            instances[key] = FmuInstance(fmu_dir / f"{fmu}.fmu", key, params[key])
        probes = {col: (instances[i], var) for col, (i, var) in PROBES.items()}
        recorder = Recorder(out_dir, probes)
        settings = Settings(mode=c["mode"], restitution=c["restitution"], rest_gap=c["gap_m"],
                            stick_velocity=c["stick_velocity_m_per_s"],
                            event_tolerance=sim["event_tolerance_s"],
                            max_step=min(sim["max_step_s"], sim["output_interval_s"]),
                            output_interval=sim["output_interval_s"])
        controller = instances["controller"]
        source = instances.get("excitation")
        gated = c["mode"] == "controlled"
        master = Master(instances["driving"], instances["piezo"], settings, recorder,
                        gate=controller if gated else None,
                        connections=[] if external else
                        [(instances["driving"], "z_base", controller, "z_base")],
                        others=([source] + ([] if gated else [controller])) if external
                        else [],
                        held_slopes=[(source, "a_base", instances[k], "a_base")
                                     for k in ("driving", "piezo", "controller")]
                        if external else [],
                        breakpoints=source)
        error = None
        bar = _Progress(progress, 0.0, sim["stop_time_s"], label)
        try:
            master.run(sim["stop_time_s"], on_step=bar)
        except FmuError as failure:
            error = str(failure)
        finally:
            bar.close()
            recorder.close()
        ledger = {f"{k}.{name}": instances[k].get(name) for k in ("driving", "piezo")
                  for name in LEDGER}
    finally:
        for instance in instances.values():
            instance.close()
    return _finish(config, master, recorder, ledger, error, out_dir)


def _ledger_warnings(config) -> list:
    """What makes the energy ledger not close (the figures are then upper bounds)."""
    if config["piezo"]["backward_coupling"]:
        return []
    return ["piezo.backward_coupling = false: the load draws no energy from the mechanics, "
            "so the harvested energy is an upper bound and the energy ledger does not close"]


def _finish(config, master, recorder, ledger, error, out_dir) -> Result:
    rows = recorder.rows
    piezo = build_models(config)["piezo"].model
    period = 2 * math.pi / piezo.natural_frequency
    t0, t1 = rows[0]["time"], rows[-1]["time"]
    intervals = phases.classify(rows, t1, period, t0)
    energy = rows[-1]["piezo.energy"] - rows[0]["piezo.energy"]
    summary = {
        "average_power_w": energy / (t1 - t0) if t1 > t0 else 0.0,
        "energy_j": energy,
        "impacts": master.stats.events["impact"] + master.stats.events["pluck"],
        "simulated_time_s": t1 - t0,
        "phases": phases.shares(intervals, rows),
        "statistics": asdict(master.stats),
        "energy_ledger": ledger,
        "log": master.log,
        "error": error,
        "warnings": _ledger_warnings(config),
    }
    if out_dir is not None:
        out = Path(out_dir)
        with open(out / "phases.csv", "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=["phase", "start", "end"])
            writer.writeheader()
            writer.writerows(intervals)
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return Result(summary, columns(rows), impact_array(recorder.impacts),
                  phase_array(intervals), error, config, out_dir)
