"""Two builds of the FMUs in one process: doStep and the impact-rich run, CPU time.

    python benchmarks/fmu_builds.py OTHER_FMU_DIR [--rounds 150] [--runs 8]

OTHER_FMU_DIR is the FMU folder of another checkout, e.g. of main:
``git archive main | tar -x -C /tmp/base``, then ``cd /tmp/base && PYTHONPATH=.
XDG_CACHE_HOME=$PWD/.cache python -c "from piezofmu.packaging.cache import ensure_fmus;
print(ensure_fmus())"``. Each build's physics is bundled under its own name, so both run
side by side with this checkout's master; only the FMUs differ. On a shared machine wall
times of separate runs can differ by 2-5x: here the two builds alternate call by call,
each figure is CPU time (``time.process_time``), the best of ``--rounds`` short batches
(doStep: repeated 1 ms, and a new length at every step as in ``fmu_step.py``) or of
``--runs`` runs of benchmarks/impact_rich.toml, and the ratios compare the two.
"""
import argparse
import itertools
import time
from pathlib import Path

from piezofmu.cosim.instance import FmuInstance
from piezofmu.packaging.cache import ensure_fmus
from piezofmu.run.config import load_config
from piezofmu.run.simulation import simulate
from piezofmu.run.wiring import fmu_parameters

CONFIG = Path(__file__).resolve().parent / "impact_rich.toml"
H = 1e-3
BATCH = {"repeated": 200, "new": 50}


def cpu_us(fn, number: int) -> float:
    start = time.process_time()
    for _ in range(number):
        fn()
    return (time.process_time() - start) / number * 1e6


def step_calls(fmu_dir: Path, params: dict) -> dict:
    """{(beam, kind): call} of the doSteps of one build."""
    calls = {}
    for key, name in (("driving", "DrivingBeam"), ("piezo", "PiezoBimorph")):
        inst, fresh = FmuInstance(fmu_dir / f"{name}.fmu", key, params[key]), itertools.count(1)
        calls[(name, "repeated")] = lambda inst=inst: inst.step(H)
        calls[(name, "new")] = lambda inst=inst, fresh=fresh: inst.step(
            H * (1 + 1e-9 * next(fresh)))
    return calls


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("other", type=Path)
    parser.add_argument("--rounds", type=int, default=150)
    parser.add_argument("--runs", type=int, default=8)
    args = parser.parse_args(argv)
    builds = {"other": args.other, "this": ensure_fmus()}
    config = load_config(CONFIG)
    params = fmu_parameters(config)
    calls = {label: step_calls(d, params) for label, d in builds.items()}
    best = {(label, case): float("inf") for label in builds for case in calls["this"]}
    for _ in range(args.rounds):
        for case in calls["this"]:
            for label in builds:
                best[(label, case)] = min(best[(label, case)],
                                          cpu_us(calls[label][case], BATCH[case[1]]))
    for name, kind in calls["this"]:
        other, this = best[("other", (name, kind))], best[("this", (name, kind))]
        print(f"{name}, doStep ({kind} length): other {other:.2f} us, this {this:.2f} us, "
              f"this / other {this / other:.3f}")
    runs = {label: float("inf") for label in builds}
    for d in builds.values():
        simulate(config, fmu_dir=d, progress=False)       # warm: extracted, imported
    for _ in range(args.runs):
        for label, d in builds.items():
            start = time.process_time()
            simulate(config, fmu_dir=d, progress=False)
            runs[label] = min(runs[label], time.process_time() - start)
    print(f"impact-rich simulate(): other {runs['other']:.4f} s, this {runs['this']:.4f} s, "
          f"this / other {runs['this'] / runs['other']:.3f}")


if __name__ == "__main__":
    main()
