"""The SSP system in libcosim: wall time per communication step, and what the FMUs cost.

    python benchmarks/ssp_step.py [--steps 4000] [--repeat 3]

``piezofmu export-ssp`` of model I (examples/model1_bounce.toml; its four FMUs: the two
beams, the controller and the compliant ContactForce, k_c = 1e8 N/m^1.5 at 4 us steps as in
tests/test_ssp.py) run in libcosim (``CosimExecution.from_ssp_file``, one worker thread,
no observer) for ``--steps`` communication steps from t = 0 (the first impact is at
0.031 s, so 4000 steps of 4 us are free flight; ``--steps 20000`` covers an impact).
Compared in the same run with a bare loop of the same four doSteps through fmpy
(``FmuInstance.step``), which is what libcosim cannot go below. Best of ``--repeat``.
"""
import argparse
import gc
import tempfile
import time
from pathlib import Path

from piezofmu.cosim.instance import FmuInstance
from piezofmu.packaging.cache import ensure_fmus
from piezofmu.packaging.ssp import export_ssp
from piezofmu.run.config import load_config

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "model1_bounce.toml"
STEP = 4e-6
STIFFNESS = 1e8


def libcosim_wall(path: Path, steps: int) -> float:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_ssp_file(str(path))
    assert execution.step(1)                      # initialization outside the timing
    start = time.perf_counter()
    assert execution.step(steps)
    wall = time.perf_counter() - start
    del execution
    gc.collect()
    return wall


def bare_wall(fmu_dir: Path, path: Path, steps: int) -> float:
    """The four FMUs of the archive stepped by STEP, nothing else (defaults as parameters:
    the cost of a doStep does not depend on the values)."""
    names = ("DrivingBeam", "PiezoBimorph", "ImpactController", "ContactForce")
    fmus = [FmuInstance(fmu_dir / f"{n}.fmu", f"bare_{n}") for n in names]
    start = time.perf_counter()
    for _ in range(steps):
        for fmu in fmus:
            fmu.step(STEP)
    wall = time.perf_counter() - start
    for fmu in fmus:
        fmu.close()
    return wall


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=4000)
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args(argv)
    fmu_dir = ensure_fmus()
    config = load_config(EXAMPLE)
    with tempfile.TemporaryDirectory() as tmp:
        path = export_ssp(config, Path(tmp) / "model1.ssp", fmu_dir=fmu_dir,
                          contact_stiffness=STIFFNESS, step_size=STEP)
        cosim = min(libcosim_wall(path, args.steps) for _ in range(args.repeat))
        bare = min(bare_wall(fmu_dir, path, args.steps) for _ in range(args.repeat))
    per_step, per_bare = 1e6 * cosim / args.steps, 1e6 * bare / args.steps
    print(f"libcosim, SSP of model I (4 FMUs, {STEP * 1e6:g} us steps): {per_step:.0f} us per "
          f"communication step over {args.steps} steps; the same four doSteps in a bare loop "
          f"{per_bare:.0f} us (libcosim {per_step / per_bare:.1f}x the bare loop)")
    return per_step


if __name__ == "__main__":
    main()
