"""The SSP system in libcosim: wall time per communication step, and what the FMUs cost.

    python benchmarks/ssp_step.py [--steps 2000] [--repeat 3]

``piezofmu export-ssp`` of model I (examples/model1_bounce.toml; its four FMUs: the two
beams, the controller and the compliant ContactForce, k_c = 1e8 N/m^1.5 at 4 us steps as in
tests/test_ssp.py) run in libcosim (``CosimExecution.from_ssp_file``, one worker thread,
no observer) for ``--repeat`` runs of ``--steps`` communication steps one after the other
from t = 0 (the first impact is at 0.031 s: 3 x 2000 steps of 4 us are free flight).
Compared in the same run with a bare loop of the same four doSteps through fmpy
(``FmuInstance.step``), which is what libcosim cannot go below. Best of ``--repeat``.
"""
import gc
import tempfile
import time
from pathlib import Path

import timing
from piezofmu.packaging.cache import ensure_fmus
from piezofmu.packaging.ssp import export_ssp
from piezofmu.run.config import load_config

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "model1_bounce.toml"
STEP = 4e-6
STIFFNESS = 1e8


def libcosim_wall(path: Path, steps: int, repeat: int) -> tuple[float, float]:
    """Best wall time and best CPU time of this process (s) of ``repeat`` runs of ``steps``
    steps, one after the other in one execution (loaded once). libcosim steps in its own
    threads: on a loaded machine the wall time also counts their waits for a core, the CPU
    time does not."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_ssp_file(str(path))
    assert execution.step(1)                      # initialization outside the timing
    best = cpu = float("inf")
    for _ in range(repeat):
        start, start_cpu = time.perf_counter(), time.process_time()
        assert execution.step(steps)
        best = min(best, time.perf_counter() - start)
        cpu = min(cpu, time.process_time() - start_cpu)
    del execution
    gc.collect()
    return best, cpu


def bare_wall(fmu_dir: Path, steps: int) -> float:
    """The four FMUs of the archive stepped by STEP, nothing else (defaults as parameters:
    the cost of a doStep does not depend on the values)."""
    names = ("DrivingBeam", "PiezoBimorph", "ImpactController", "ContactForce")
    return timing.bare_loop(fmu_dir, [(n, f"bare_{n}", None) for n in names], steps, STEP)


def main(argv=None):
    args = timing.arguments(__doc__, argv, steps=2000, repeat=3)
    fmu_dir = ensure_fmus()
    config = load_config(EXAMPLE)
    with tempfile.TemporaryDirectory() as tmp:
        path = export_ssp(config, Path(tmp) / "model1.ssp", fmu_dir=fmu_dir,
                          contact_stiffness=STIFFNESS, step_size=STEP)
        cosim, cpu = libcosim_wall(path, args.steps, args.repeat)
        bare = min(bare_wall(fmu_dir, args.steps) for _ in range(args.repeat))
    per_step, per_bare = 1e6 * cosim / args.steps, 1e6 * bare / args.steps
    print(f"libcosim, SSP of model I (4 FMUs, {STEP * 1e6:g} us steps): {per_step:.0f} us wall "
          f"({1e6 * cpu / args.steps:.0f} us CPU) per communication step over {args.steps} "
          f"steps; the same four doSteps in a bare loop "
          f"{per_bare:.0f} us (libcosim {per_step / per_bare:.1f}x the bare loop)")
    return per_step


if __name__ == "__main__":
    main()
