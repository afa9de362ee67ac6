"""The harvester's FMUs in another host: libcosim (libcosimpy), built two ways.

1. From the SSP archive that ``piezofmu export-ssp`` writes: libcosim reads the four
   components, their connections, the parameter values and the fixed step from it.
2. From the FMUs one by one: the same components, connections and values, set up by hand
   through libcosimpy's API (what a user of another host would do), for the sinusoidal
   base motion each beam FMU generates itself.

libcosim has no master-level impact events, so both use the compliant ``ContactForce`` FMU
(Hunt-Crossley, docs/fmu_hosts.md). The script prints the harvested energy and average
power of both runs (the same system, so the same numbers) and of the event-exact
orchestrator, which they approach as the contact stiffness grows.

    pip install libcosimpy          # (or the project's [test] extra)
    python examples/libcosim_host.py [CONFIG] [--stop S] [--out DIR]
"""
import argparse
from pathlib import Path

import piezofmu

try:
    import libcosimpy  # noqa: F401
except ImportError:
    raise SystemExit("examples/libcosim_host.py needs libcosimpy: pip install libcosimpy") \
        from None
from libcosimpy.CosimEnums import CosimVariableType as Type
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave
from piezofmu.packaging.ssp import COMPONENTS, CONNECTIONS, GATE, contact_parameters, export_ssp
from piezofmu.run.wiring import fmu_parameters

EXAMPLES = Path(__file__).resolve().parent
# k_c (N/m^1.5) and the fixed step (s): a contact of model I lasts 0.56 ms at 1 m/s, 0.74 ms
# at 0.25 m/s (ssp.contact_duration): some 30 steps per contact; over 0.3 s the power is
# 0.4 % below the event-exact run (printed below)
CONTACT_STIFFNESS, STEP = 1e6, 20e-6


def harvested_energy(execution, stop):
    """Run ``execution`` to ``stop`` (s); the piezo FMU's harvested energy (J) at the end."""
    index = {s.name.decode(): s.index for s in execution.slave_infos()}
    ref = {v.name.decode(): v.reference for v in execution.slave_variables(index["piezo"])}
    last = CosimObserver.create_last_value()
    execution.add_observer(last)
    assert execution.simulate_until(int(round(stop * 1e9))), "libcosim failed"
    return last.last_real_values(index["piezo"], [ref["energy"]])[0]


def from_ssp(config, fmu_dir, out):
    """libcosim reads everything from the archive: components, connections, values, step."""
    path = export_ssp(config, out / "harvester.ssp", fmu_dir=fmu_dir,
                      contact_stiffness=CONTACT_STIFFNESS, step_size=STEP)
    return CosimExecution.from_ssp_file(str(path))


def one_by_one(config, fmu_dir):
    """The same system by hand: add each FMU, set its parameters, connect the variables."""
    execution = CosimExecution.from_step_size(int(round(STEP * 1e9)))
    values = {**fmu_parameters(config), "contact": contact_parameters(config, CONTACT_STIFFNESS)}
    index, refs = {}, {}
    for name, model in COMPONENTS.items():
        index[name] = execution.add_local_slave(CosimLocalSlave(
            fmu_path=str(fmu_dir / f"{model}.fmu"), instance_name=name))
        refs[name] = {v.name.decode(): v.reference for v in execution.slave_variables(index[name])}
        for key, value in values[name].items():
            kind = {bool: "boolean", str: "string"}.get(type(value), "real")
            setter = getattr(execution, f"{kind}_initial_value")
            assert setter(index[name], refs[name][key], value if kind != "real" else float(value))
    gated = config["contact"]["mode"] == "controlled"
    for src, out, dst, inp in CONNECTIONS + ([GATE] if gated else []):
        connect = execution.connect_boolean_variables if out == "engaged" else \
            execution.connect_real_variables
        assert connect(index[src], refs[src][out], index[dst], refs[dst][inp]) == 0
    return execution


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("config", nargs="?", default=EXAMPLES / "model1_bounce.toml")
    p.add_argument("--stop", type=float, default=0.3, help="simulated time, s")
    p.add_argument("--out", type=Path, default=Path("out/libcosim_host"))
    args = p.parse_args(argv)
    log_output_level(CosimLogLevel.WARNING)
    config = piezofmu.load_config(args.config, {"simulation.stop_time_s": args.stop})
    fmu_dir = piezofmu.build_fmus(args.out / "fmus")[0].parent
    reference = piezofmu.simulate(config, fmu_dir=fmu_dir, progress=False)
    runs = {"libcosim, from the SSP archive": from_ssp(config, fmu_dir, args.out),
            "libcosim, FMUs one by one": one_by_one(config, fmu_dir)}
    print(f"{args.config}, {args.stop:g} s; compliant contact k_c = {CONTACT_STIFFNESS:g} "
          f"N/m^1.5, fixed step {STEP * 1e6:g} us")
    for label, execution in runs.items():
        energy = harvested_energy(execution, args.stop)
        print(f"{label:<34} energy {energy:.6e} J, average power {energy / args.stop:.6e} W")
    energy = reference.summary["energy_j"]
    print(f"{'orchestrator (exact impacts)':<34} energy {energy:.6e} J, average power "
          f"{energy / args.stop:.6e} W")


if __name__ == "__main__":
    main()
