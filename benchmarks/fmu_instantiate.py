"""The cost of one FMU instance as simulate() makes it, per FMU of piezofmu.fmi.

    python benchmarks/fmu_instantiate.py [--batch 10] [--repeat 15] [--against DIR]

An instance is ``FmuInstance``: fmi2Instantiate, the start values, fmi2SetupExperiment and
the initialization mode (a beam builds its physics at fmi2ExitInitializationMode), then
its close (fmi2Terminate, fmi2FreeInstance). Start values: the impact-rich run's
(benchmarks/impact_rich.toml) for the beams and the controller, the defaults for
ContactForce, a 14 Hz / 4 mm sine for BaseExcitation. ``--against DIR``: also the FMUs in
DIR (another build, e.g. an older commit's cache folder), alternating with this build's in
each round of the same process. Each figure is the best mean over ``--repeat`` rounds of a
batch of ``--batch`` instances (the machine is shared: the best is the least disturbed);
each FMU's first instance (its extraction, imports and library) is made before.
"""
from pathlib import Path

import timing
from piezofmu.cosim.instance import FmuInstance
from piezofmu.packaging.cache import ensure_fmus
from piezofmu.run.config import load_config
from piezofmu.run.wiring import fmu_parameters

CONFIG = Path(__file__).resolve().parent / "impact_rich.toml"


def start_values() -> dict:
    """{FMU name: start values} (module doc)."""
    params = fmu_parameters(load_config(CONFIG))
    return {"DrivingBeam": params["driving"], "PiezoBimorph": params["piezo"],
            "ImpactController": params["controller"], "ContactForce": {},
            "BaseExcitation": {"amplitude": 4e-3, "frequency": 14.0}}


def instances(fmu: Path, values: dict, count: int):
    """A function that makes and closes ``count`` instances of ``fmu``."""
    return lambda: [FmuInstance(fmu, f"i{i}", values).close() for i in range(count)]


def main(argv=None):
    args = timing.arguments(__doc__, argv, batch=10, repeat=15, against="")
    folders = {"this build": ensure_fmus()}
    if args.against:
        folders["--against"] = Path(args.against)
    for name, values in start_values().items():
        batches = [instances(folder / f"{name}.fmu", values, args.batch)
                   for folder in folders.values()]
        for run in batches:
            run()
        best, _ = timing.best_of_interleaved(args.repeat, *batches)
        print(f"{name}: " + ", ".join(f"{label} {1e3 * wall / args.batch:.2f} ms"
                                      for label, wall in zip(folders, best)))


if __name__ == "__main__":
    main()
