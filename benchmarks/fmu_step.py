"""One FMU doStep through fmpy: a repeated step length and a new one, per beam FMU.

    python benchmarks/fmu_step.py [--batch 200] [--repeat 30]

DrivingBeam and PiezoBimorph of issue 13's impact-rich run (benchmarks/impact_rich.toml).
"repeated": every doStep 1 ms; "new": every doStep a length not used before (as event
location asks), 1 ms (1 + k 1e-9). Each figure is the best batch mean of ``--repeat``
batches of ``--batch`` calls (the machine is shared: the best batch is the least
disturbed). Paths compared in the same run: fmpy's ``FMU2Slave.doStep`` (its Python
wrapper), the master's ``FmuInstance.step`` (fmpy's ctypes function called directly), and
the Python physics alone in this process (``BeamSubsystem.step``), which the FMU call
cannot go below.
"""
import itertools

import timing
from piezofmu.cosim.instance import FmuInstance
from piezofmu.packaging.cache import ensure_fmus
from piezofmu.run.config import load_config
from piezofmu.run.wiring import build_models, fmu_parameters

CONFIG = __import__("pathlib").Path(__file__).resolve().parent / "impact_rich.toml"
H = 1e-3


def main(argv=None):
    args = timing.arguments(__doc__, argv, batch=200, repeat=30)
    fmu_dir = ensure_fmus()
    config = load_config(CONFIG)
    params, models = fmu_parameters(config), build_models(config)
    figures = {}
    for key, name in (("driving", "DrivingBeam"), ("piezo", "PiezoBimorph")):
        inst = FmuInstance(fmu_dir / f"{name}.fmu", key, params[key])
        sub = models[key]
        sub.set_initial(0.0, 0.0, 0.0)
        fresh = itertools.count(1)
        clock = [0.0]

        def fmpy_step(h):
            inst.fmu.doStep(clock[0], h)
            clock[0] += h
        row = {
            "fmpy FMU2Slave.doStep": (lambda: fmpy_step(H),
                                      lambda: fmpy_step(H * (1 + 1e-9 * next(fresh)))),
            "FmuInstance.step": (lambda: inst.step(H),
                                 lambda: inst.step(H * (1 + 1e-9 * next(fresh)))),
            "physics alone": (lambda: sub.step(H),
                              lambda: sub.step(H * (1 + 1e-9 * next(fresh)))),
        }
        for path, (repeated, new) in row.items():
            figures[(name, path)] = (timing.best_batch_us(repeated, args.batch, args.repeat),
                                     timing.best_batch_us(new, args.batch, args.repeat))
        inst.close()
    for (name, path), (repeated, new) in figures.items():
        print(f"{name}, {path}: repeated step length {repeated:.1f} us, new step length "
              f"{new:.1f} us")
    return figures


if __name__ == "__main__":
    main()
