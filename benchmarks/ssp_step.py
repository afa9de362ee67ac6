"""The SSP system in libcosim: wall time per communication step, and what the FMUs cost.

    python benchmarks/ssp_step.py [--steps 2000] [--repeat 3]

``piezofmu export-ssp`` of model I (examples/model1_bounce.toml; its four FMUs: the two
beams, the controller and the compliant ContactForce, k_c = 1e8 N/m^1.5 at 4 us steps as in
tests/test_ssp.py) run in libcosim (``CosimExecution.from_ssp_file``, no observer) for
``--repeat`` runs of ``--steps`` communication steps one after the other from t = 0 (the
first impact is at 0.031 s: 3 x 2000 steps of 4 us are free flight), with the export's
``numWorkerThreads="0"`` (every FMU call in the calling thread) and, for comparison, with
one worker thread (the export's setting before). Compared in the same run with a bare loop
of the same four doSteps through fmpy (``FmuInstance.step``). Best of ``--repeat``.

Then the FMI calls libcosim makes per step, counted by wrapping the slaves' methods (the
Python FMUs live in this interpreter), with the time each spends in Python: the rest of a
step is pythonfmu's C++ wrapper, libcosim and, with worker threads, the threads' hand-offs.
"""
import collections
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
FMI_METHODS = ("do_step", "get_real", "get_boolean", "get_integer", "get_string",
               "set_real", "set_boolean", "set_integer", "set_string")


def execution(path: Path):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.WARNING)
    loaded = CosimExecution.from_ssp_file(str(path))
    assert loaded.step(1)                          # initialization outside the timing
    return loaded


def libcosim_wall(path: Path, steps: int, repeat: int) -> tuple[float, float]:
    """Best wall time and best CPU time of this process (s) of ``repeat`` runs of ``steps``
    steps, one after the other in one execution (loaded once). Worker threads wait for a
    core on a loaded machine: the wall time counts those waits, the CPU time does not."""
    loaded = execution(path)
    best = cpu = float("inf")
    for _ in range(repeat):
        start, start_cpu = time.perf_counter(), time.process_time()
        assert loaded.step(steps)
        best = min(best, time.perf_counter() - start)
        cpu = min(cpu, time.process_time() - start_cpu)
    del loaded
    gc.collect()
    return best, cpu


def call_census(path: Path, steps: int) -> dict:
    """({(FMU, method): (calls per step, values per call, us in Python per call)}, us per
    step) of the FMI calls libcosim makes into the slaves over ``steps`` steps (the times
    include the counting wrapper's own)."""
    from pythonfmu import Fmi2Slave
    loaded = execution(path)
    calls, values, spent = collections.Counter(), collections.Counter(), collections.Counter()
    for slave in [o for o in gc.get_objects() if isinstance(o, Fmi2Slave)]:
        for method in FMI_METHODS:
            def counted(*args, _call=getattr(slave, method), _key=(type(slave).__name__, method)):
                start = time.perf_counter()
                result = _call(*args)
                spent[_key] += time.perf_counter() - start
                calls[_key] += 1
                values[_key] += len(args[0]) if _key[1] != "do_step" else 0
                return result
            setattr(slave, method, counted)            # pythonfmu looks methods up per call
    start = time.perf_counter()
    assert loaded.step(steps)
    wall = time.perf_counter() - start
    del loaded
    gc.collect()
    census = {key: (n / steps, values[key] / n, 1e6 * spent[key] / n) for key, n in calls.items()}
    return census, 1e6 * wall / steps


def bare_wall(fmu_dir: Path, steps: int) -> float:
    """The four FMUs of the archive stepped by STEP, nothing else (defaults as parameters:
    the cost of a doStep does not depend on the values)."""
    names = ("DrivingBeam", "PiezoBimorph", "ImpactController", "ContactForce")
    return timing.bare_loop(fmu_dir, [(n, f"bare_{n}", None) for n in names], steps, STEP)


def main(argv=None):
    args = timing.arguments(__doc__, argv, steps=2000, repeat=3)
    fmu_dir = ensure_fmus()
    config = load_config(EXAMPLE)
    per_step = {}
    with tempfile.TemporaryDirectory() as tmp:
        paths = {threads: export_ssp(config, Path(tmp) / f"model1_{threads}.ssp",
                                     fmu_dir=fmu_dir, contact_stiffness=STIFFNESS,
                                     step_size=STEP, worker_threads=threads)
                 for threads in (0, 1)}
        for threads, path in paths.items():
            wall, cpu = libcosim_wall(path, args.steps, args.repeat)
            per_step[threads] = (1e6 * wall / args.steps, 1e6 * cpu / args.steps)
        bare = 1e6 * min(bare_wall(fmu_dir, args.steps) for _ in range(args.repeat)) / args.steps
        census, counted_us = call_census(paths[0], args.steps)
    for threads, (wall, cpu) in per_step.items():
        print(f"libcosim, SSP of model I (4 FMUs, {STEP * 1e6:g} us steps), numWorkerThreads="
              f"{threads}{' (the export default)' if threads == 0 else ''}: {wall:.0f} us wall "
              f"({cpu:.0f} us CPU) per communication step over {args.steps} steps; the same "
              f"four doSteps in a bare loop {bare:.0f} us (libcosim {wall / bare:.1f}x the bare "
              "loop)")
    python_us = 0.0
    for (fmu, method), (rate, width, cost) in sorted(census.items()):
        if rate >= 0.01:
            print(f"  FMI calls per step: {fmu}.{method} {rate:.2f} x {width:.0f} values, "
                  f"{cost:.1f} us each in Python")
            python_us += rate * cost
    print(f"  counted run (numWorkerThreads=0): {counted_us:.0f} us per step, {python_us:.0f} us "
          "of it in the slaves' Python methods (the counting wrapper included)")
    return per_step[0][0]


if __name__ == "__main__":
    main()
