#!/usr/bin/env python3
"""Drive the harvester FMUs with a base motion from another FMU, in fmpy and in libcosim.

``python examples/couple_base_motion.py [--stop S]``. The "other FMU" here is piezofmu's
own BaseExcitation (a 4-12 Hz chirp); any FMU with a base-acceleration output (m/s^2) takes
its place. The DrivingBeam gets ``external_base = true`` and integrates its input
``a_base``; the start values ``z_base_start``, ``zdot_base_start`` are the source's base
displacement and velocity at t = 0.

* fmpy (a loop written here): before every doStep the beam gets a_base and, since the
  source declares maxOutputDerivativeOrder = 1, its time derivative through
  fmi2GetRealOutputDerivatives -> fmi2SetRealInputDerivatives: a first-order hold.
  The beam's own z_base then follows the source's to rounding for a smooth motion up to
  the hold's O(h^2) per step (exact for a piecewise-linear record whose samples the steps
  end on).
* libcosim (libcosimpy): connect_real_variables(source.a_base -> beam.a_base); its
  fixed-step algorithm holds the input over each step (libcosim sets no input
  derivatives), so z_base lags by O(h): take short steps.
Both print the largest difference between the beam's z_base and the source's.
"""
import argparse
import gc
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from piezofmu.cosim.instance import FmuInstance   # noqa: E402  (fmpy's FMU2Slave by name)
from piezofmu.packaging.cache import ensure_fmus  # noqa: E402

SOURCE = {"kind": "chirp", "start_hz": 4.0, "stop_hz": 12.0, "duration": 2.0,
          "amplitude": 2e-3}
BEAM = {"mass": 4e-4, "stiffness": 1.0, "damping_ratio": 0.02, "external_base": True}


def with_fmpy(fmu_dir: Path, stop: float, step: float, first_order: bool = True) -> float:
    """Largest |z_base(beam) - z_base(source)| (m); ``first_order=False`` holds a_base."""
    source = FmuInstance(fmu_dir / "BaseExcitation.fmu", "source", SOURCE)
    zb, zbd = source.get("z_base", "zdot_base")
    beam = FmuInstance(fmu_dir / "DrivingBeam.fmu", "beam",
                       {**BEAM, "z_base_start": zb, "zdot_base_start": zbd,
                        "z_start": zb, "zdot_start": zbd})
    worst = 0.0
    try:
        for _ in range(int(round(stop / step))):
            beam.set(a_base=source.get("a_base"))
            if first_order:
                beam.set_derivative("a_base", source.get_derivative("a_base"))
            beam.step(step)
            source.step(step)
            worst = max(worst, abs(beam.get("z_base") - source.get("z_base")))
    finally:
        beam.close()
        source.close()
    return worst


def with_libcosim(fmu_dir: Path, stop: float, step: float) -> float:
    """Largest |z_base(beam) - z_base(source)| (m) in libcosim (a_base held)."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_step_size(int(round(step * 1e9)))
    slaves = {name: CosimLocalSlave(fmu_path=str(fmu_dir / f"{model}.fmu"), instance_name=name)
              for name, model in (("source", "BaseExcitation"), ("beam", "DrivingBeam"))}
    index = {name: execution.add_local_slave(slave) for name, slave in slaves.items()}
    refs = {name: {v.name.decode(): v.reference for v in execution.slave_variables(i)}
            for name, i in index.items()}
    for name, value in SOURCE.items():
        if isinstance(value, str):
            execution.string_initial_value(index["source"], refs["source"][name], value)
        else:
            execution.real_initial_value(index["source"], refs["source"][name], value)
    zb, zbd = 0.0, 2e-3 * 2 * 3.141592653589793 * 4.0    # the chirp at t = 0: z, zdot
    start = {**BEAM, "z_base_start": zb, "zdot_base_start": zbd, "z_start": zb,
             "zdot_start": zbd}
    for name, value in start.items():
        if isinstance(value, bool):
            execution.boolean_initial_value(index["beam"], refs["beam"][name], value)
        else:
            execution.real_initial_value(index["beam"], refs["beam"][name], value)
    execution.connect_real_variables(index["source"], refs["source"]["a_base"],
                                     index["beam"], refs["beam"]["a_base"])
    n = int(round(stop / step))
    series = CosimObserver.create_time_series(buffer_size=n + 16)
    execution.add_observer(series)
    for name in ("source", "beam"):
        series.start_time_series(index[name], refs[name]["z_base"], CosimVariableType.REAL)
    execution.simulate_until(int(round(stop * 1e9)))
    values = {name: series.time_series_real_samples(index[name], refs[name]["z_base"],
                                                   from_step=1, sample_count=n + 8)[2]
              for name in ("source", "beam")}
    del series, execution, slaves
    gc.collect()
    return max(abs(a - b) for a, b in zip(values["beam"], values["source"]))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop", type=float, default=1.0, help="simulated time, s")
    args = parser.parse_args(argv)
    fmu_dir = ensure_fmus()
    for first_order, how in ((True, "first-order hold"), (False, "held input")):
        worst = with_fmpy(fmu_dir, args.stop, 1e-3, first_order)
        print(f"fmpy, {how}, 1 ms steps: largest |z_base(beam) - z_base(source)| = "
              f"{worst:.3g} m")
    try:
        worst = with_libcosim(fmu_dir, args.stop, 1e-4)
    except ImportError:
        print("libcosim: libcosimpy is not installed (pip install libcosimpy)")
        return 0
    print(f"libcosim, held input, 0.1 ms steps: largest |z_base(beam) - z_base(source)| = "
          f"{worst:.3g} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
