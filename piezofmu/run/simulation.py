"""``simulate(config)``: run the harvester of a config through its FMUs on fmpy."""
import json
import math
import sys
from dataclasses import asdict
from pathlib import Path

from . import checkpoint, export, guards, outputs, signals
from ..packaging.cache import ensure_fmus
from .config import load_config
from .excitation import sine_period
from ..cosim.instance import FmuError, FmuInstance
from ..cosim.master import Master, Settings
from ..cosim.record import Recorder
from .phases import PhaseTracker
from .result import Result, from_store, open_result
from .store import RunStore, WindowStatistics, read_columns
from .wiring import fmu_parameters, structural_models

FMUS = (("excitation", "BaseExcitation"), ("driving", "DrivingBeam"),
        ("piezo", "PiezoBimorph"), ("controller", "ImpactController"))

PROBES = {"driving.z": ("driving", "z"), "driving.zdot": ("driving", "zdot"),
          "piezo.z": ("piezo", "z"), "piezo.zdot": ("piezo", "zdot"),
          "piezo.voltage": ("piezo", "voltage"), "piezo.power": ("piezo", "power"),
          "piezo.energy": ("piezo", "energy"), "controller.x": ("controller", "x"),
          "controller.engaged": ("controller", "engaged")}
LEDGER = ("work_base", "work_contact", "energy_dissipated", "energy_stored")
#: checked finite after every communication step
WATCHED = {"driving": ("z", "zdot", "energy_stored"),
           "piezo": ("z", "zdot", "voltage", "energy", "energy_stored")}


class _Progress:
    """A tqdm bar over simulated time with impacts and harvested energy so far and the time
    left, shown only after a second of wall time."""

    def __init__(self, enabled, start: float, stop: float, label: str, status=None):
        self.bar, self.status = None, status
        if enabled is None:
            enabled = sys.stderr.isatty()
        if enabled:
            from tqdm import tqdm
            self.bar = tqdm(total=stop - start, initial=0.0, delay=1.0, desc=label,
                            unit="s sim", mininterval=0.5,
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.4g}/{total:.4g} "
                                       "s [{elapsed}<{remaining}]{postfix}")
        self.start, self.done = start, 0.0
        self._every = 1e-3 * (stop - start)     # s: an update's least advance (0.1 %)

    def __call__(self, time: float):
        if self.bar is not None and time - self.start - self.done > self._every:
            if self.status is not None:
                self.bar.set_postfix_str(self.status(), refresh=False)
            self.bar.update(time - self.start - self.done)
            self.done = time - self.start

    def close(self):
        if self.bar is not None:
            self.bar.close()


def simulate(config, out_dir=None, fmu_dir=None, progress=None, label="simulate",
             resume=False, max_output_gb=None) -> Result:
    """Run a config (dict from ``load_config`` or a path to a TOML file).

    With ``out_dir`` the rows go to ``out_dir/spool`` as they are made (constant memory),
    checkpoints are taken as ``[output]`` says, and at the end the results are written as
    CSV (timeseries, impacts, phases, windows; units in units.json) and/or results.h5, with
    summary.json. ``resume``: continue from the checkpoint in ``out_dir`` (CheckpointError if
    it belongs to another config or FMU build; from the start if there is none).
    ``progress``: a progress bar (None: when stderr is a terminal). An FMU error or a
    non-finite state ends the run; what was simulated until then is kept and written, and
    ``Result.error`` says why. ``run.outputs``: the folder is locked, and summary.json says
    ``"complete": false`` until the run has ended; SIGINT/SIGTERM end the run the same way,
    then raise ``run.signals.Interrupted`` (a KeyboardInterrupt carrying the Result). A run
    whose timeseries would exceed ``max_output_gb`` (default 1) is refused (ConfigError).
    """
    if not isinstance(config, dict):
        config = load_config(config)
    if resume and out_dir is None:
        raise ValueError("resume needs out_dir")
    if config["output"]["record"] == "full":
        guards.check_output_size(config, max_output_gb)
    with outputs.RunFolder(out_dir, {"label": label}) as folder, \
            signals.stop_signals() as stop:
        result = _run(config, out_dir, ensure_fmus(fmu_dir), progress, label, resume, folder,
                      stop)
    if result.summary.get("interrupted"):
        raise signals.Interrupted(result.error, result, label, out_dir)
    return result


def _run(config, out_dir, fmu_dir, progress, label, resume, folder, stop) -> Result:
    params = fmu_parameters(config)
    c, sim, output = config["contact"], config["simulation"], config["output"]
    external = "excitation" in params
    paths = {key: fmu_dir / f"{fmu}.fmu" for key, fmu in FMUS
             if key != "excitation" or external}
    stamp = checkpoint.fingerprint(config, paths) if out_dir is not None else None
    saved = checkpoint.load(out_dir, stamp) if resume else None
    if out_dir is not None and not saved:      # a new run: nothing of an older one stays
        folder.remove_older_run()
        checkpoint.discard(out_dir)
    if saved and saved["complete"]:
        return open_finished(out_dir, config)
    folder.start()
    models = structural_models(config)
    instances = {}
    # the controller only where it gates contact: an FMU nobody reads is not stepped
    used = ("driving", "piezo") + (("controller",) if c["mode"] == "controlled" else ())
    try:
        if external:   # BaseExcitation drives the beams and the controller
            instances["excitation"] = FmuInstance(paths["excitation"], "excitation",
                                                  params["excitation"])
            zb, zbd = instances["excitation"].get("z_base", "zdot_base")
            for key in ("driving", "piezo", "controller"):
                params[key].update(z_base_start=zb, zdot_base_start=zbd)
        for key, path in paths.items():
            if key in used:
                instances[key] = FmuInstance(path, key, params[key])
        # the stored energy at the run's start (before a checkpoint moves the FMUs on)
        initial_stored = sum(instances[key].get("energy_stored") for key in WATCHED)
        if saved:
            checkpoint.restore_fmus(instances, saved)
        probes = {col: (instances[i], var) for col, (i, var) in PROBES.items()
                  if i in instances}
        window = output["window_s"] or _base_period(config)
        tracker = PhaseTracker(2 * math.pi / models["piezo"].natural_frequency)
        try:
            store = RunStore(out_dir, _columns(probes), output["record"] == "full",
                             [tracker, WindowStatistics(window)],
                             saved["store"]["counts"] if saved else None)
        except ValueError as damaged:       # a spool shorter than its checkpoint says
            raise checkpoint.CheckpointError(str(damaged)) from None
        if saved:
            store.restore_observers(saved["store"])
        recorder = Recorder(None, probes, sink=store)
        settings = Settings(mode=c["mode"], restitution=c["restitution"], rest_gap=c["gap_m"],
                            stick_velocity=c["stick_velocity_m_per_s"],
                            event_tolerance=sim["event_tolerance_s"],
                            max_step=min(sim["max_step_s"], sim["output_interval_s"]),
                            output_interval=sim["output_interval_s"],
                            output_derivatives=sim["predict_events"])
        controller = instances.get("controller")
        source = instances.get("excitation")
        followers = [k for k in ("driving", "piezo", "controller") if k in instances]
        master = Master(instances["driving"], instances["piezo"], settings, recorder,
                        gate=controller,
                        connections=[] if external or controller is None else
                        [(instances["driving"], "z_base", controller, "z_base")],
                        others=[source] if external else [],
                        held_slopes=[(source, "a_base", instances[k], "a_base")
                                     for k in followers] if external else [],
                        breakpoints=source)
        if saved:
            master.set_state(saved["master"])
        bar = _Progress(progress, master.time if saved else 0.0, sim["stop_time_s"],
                        label, lambda: _status(master, tracker))
        saver = None
        if out_dir is not None and (output["checkpoint_interval_s"] or
                                    output["checkpoint_wall_s"]):
            saver = checkpoint.Checkpointer(out_dir, stamp, master, instances, store,
                                            output["checkpoint_interval_s"],
                                            output["checkpoint_wall_s"])
        watch = guards.FiniteWatch({key: (instances[key], WATCHED[key]) for key in WATCHED})
        on_step = after_each_step(bar if bar.bar is not None else None, saver, watch, stop)
        error = interrupted = None
        try:
            stop(master.time)
            master.run(sim["stop_time_s"], on_step=on_step, resume=bool(saved))
        except (FmuError, guards.NonFiniteState) as failure:
            error = str(failure)
        except signals.StopRequested as request:
            error = interrupted = str(request)
            recorder.row(master, "interrupted")     # the timeseries reaches the stop
        finally:
            bar.close()
        ledger = {f"{k}.{name}": value for k in ("driving", "piezo")      # one read each
                  for name, value in zip(LEDGER, instances[k].get(*LEDGER))}
        store.finish(sim["stop_time_s"])
        if saver is not None and error is None:
            saver.save()        # at the end: a run killed while exporting resumes here
    finally:
        for instance in instances.values():
            instance.close()
    checks = {"complete": error is None, "interrupted": interrupted is not None,
              "initial_stored": initial_stored, "models": models}
    try:
        result = _finish(config, master, store, tracker, ledger, error, out_dir, stamp, checks)
    finally:
        store.close()
    if saver is not None and error is None:
        checkpoint.mark_complete(out_dir)
        if output["format"] != "csv":   # results.h5 holds it all: the spool's copy goes
            store.remove_tables()
            return open_result(out_dir)
    return result


def after_each_step(*calls):
    """``Master.run``'s on_step: each of ``calls`` in order, those that are None (a bar
    that is not shown, no checkpoints) left out, as they would be called for nothing."""
    calls = [call for call in calls if call is not None]
    if len(calls) == 2:     # the usual pair (FiniteWatch, the stop check): no loop
        first, second = calls

        def on_pair(time: float):
            first(time)
            second(time)
        return on_pair

    def on_step(time: float):
        for call in calls:
            call(time)
    return on_step


def _base_period(config) -> float:
    """One period of a sine base motion, else 1 s (the default statistics window)."""
    return sine_period(config) or 1.0


def _columns(probes) -> list:
    """(name, dtype, unit) of the timeseries columns, in the recorder's order."""
    columns = [("time", "<f8", "s"), ("event", "<u1", None)]
    for name, (instance, variable) in probes.items():
        var = instance.variables[variable]
        columns.append((name, "<i1" if var.type == "Boolean" else "<f8",
                        getattr(var, "unit", None) or _declared_unit(var)))
    return columns + [("contact.force", "<f8", "N")]


def _declared_unit(var):
    declared = getattr(var, "declaredType", None)
    return getattr(declared, "unit", None) if declared is not None else None


def _status(master, tracker) -> str:
    events = master.stats.events
    energy = tracker.last[1] - tracker.first[1] if tracker.first else 0.0
    return f"impacts={events['impact'] + events['pluck']}, energy={energy:.4g} J"


def _finish(config, master, store, tracker, ledger, error, out_dir, stamp, checks) -> Result:
    (t0, e0), (t1, e1) = tracker.first, tracker.last
    energy = e1 - e0
    totals = guards.run_ledger(ledger, checks["initial_stored"], energy)
    ledger = {**ledger, "initial_stored_j": checks["initial_stored"],
              "imbalance_j": totals.residual}
    summary = {
        "average_power_w": energy / (t1 - t0) if t1 > t0 else 0.0,
        "energy_j": energy,
        "impacts": master.stats.events["impact"] + master.stats.events["pluck"],
        "simulated_time_s": t1 - t0,
        "phases": tracker.shares(),
        "statistics": asdict(master.stats),
        "energy_ledger": ledger,
        "log": master.log,
        "error": error,
        "complete": checks["complete"],
        "interrupted": checks["interrupted"],
        "warnings": (guards.config_warnings(config, checks["models"])
                     + guards.ledger_warnings(totals, config["piezo"]["backward_coupling"])),
        "files": [],            # the files this run wrote (the next run removes them)
    }
    if out_dir is not None:
        out, kind = Path(out_dir), config["output"]["format"]
        written = [p.name for p in export.write_csv(out, store)] if kind != "hdf5" else []
        written += [export.RESULTS_H5] if kind != "csv" else []
        summary["files"] = [name for name in outputs.OUTPUT_FILES
                            if name in written or name == "summary.json"]
        if kind != "csv":
            export.write_hdf5(out / export.RESULTS_H5, store, config, summary, stamp)
        outputs.write_json(out / "summary.json", summary)
    return from_store(store, summary, config, error, out_dir)


def open_finished(out_dir, config) -> Result:
    """The Result of the complete run in ``out_dir``: results.h5, else its spool and
    summary.json."""
    if config["output"]["format"] != "csv":
        return open_result(out_dir)
    summary = json.loads((Path(out_dir) / "summary.json").read_text())
    store = RunStore(out_dir, read_columns(out_dir), config["output"]["record"] == "full",
                     counts=checkpoint.load_counts(out_dir))
    store.close()
    return from_store(store, summary, config, summary["error"], out_dir)
