"""The FMU-side cost of each call a master makes on the FMUs, through fmpy.

    python benchmarks/fmu_step.py [--batch 200] [--repeat 30]

DrivingBeam and PiezoBimorph of issue 13's impact-rich run (benchmarks/impact_rich.toml),
and the same beams driven through their input a_base (external_base, as a BaseExcitation
FMU drives them; their matrix is defective: no eigenvector basis).
doStep: "repeated": every doStep 1 ms; "new": every doStep a length not used before (as
event location asks), 1 ms (1 + k 1e-9). Paths compared in the same run: fmpy's
``FMU2Slave.doStep`` (its Python wrapper), the master's ``FmuInstance.step`` (fmpy's ctypes
function called directly), and the Python physics alone in this process
(``BeamSubsystem.step``), which the FMU call cannot go below.

The other calls of a communication point, on the beams and on the other FMUs of
piezofmu.fmi (ImpactController, ContactForce, BaseExcitation, each also timed for a doStep
of 1 ms): the batched read of every Real output in one fmi2GetReal (the master's
``FmuInstance.read``: fmpy's ctypes function with preallocated arrays; and fmpy's
``FMU2Slave.getReal``, which builds them per call), an fmi2SetReal of one input
(``FMU2Slave.setReal``), and the state calls of a rollback (``FmuInstance.get_state`` +
``free_state``, and ``set_state``).

The beams compute the energy integrals of a step of a new length only when the ledger
is next needed (the next doStep, a read of a ledger output; a saved FMU state carries
the pending step), so a doStep
alone does not show the whole cost of a step. Two patterns show it:
  * a communication point of a repeated length: doStep + the batched fmi2GetReal of every
    Real output;
  * an event-location trial: setFMUstate back to the saved state, doStep of a length not
    used before, fmi2GetReal of z and zdot (not of the ledger: the integrals of a length
    that is rolled back are never computed). Each part is timed alone, the whole too.

Each figure is the best batch mean of ``--repeat`` batches of ``--batch`` calls (the
machine is shared: the best batch is the least disturbed).
"""
import itertools

import timing
from piezofmu.cosim.instance import FmuInstance
from piezofmu.packaging.cache import ensure_fmus
from piezofmu.run.config import load_config
from piezofmu.run.wiring import build_models, fmu_parameters

CONFIG = __import__("pathlib").Path(__file__).resolve().parent / "impact_rich.toml"
H = 1e-3
EXTERNAL_BASE = {"external_base": True, "base_excited": True}
#: the other FMUs of piezofmu.fmi: (name, start values from the run's, an input to set)
OTHERS = (("ImpactController", lambda params: params["controller"], "z_base"),
          ("ContactForce", lambda params: {}, "z_lower"),
          ("BaseExcitation", lambda params: {"amplitude": 4e-3, "frequency": 14.0}, None))


def step_paths(inst, sub):
    """{path: (repeated step, new step length)} of the doStep paths."""
    fresh = itertools.count(1)
    clock = [0.0]

    def fmpy_step(h):
        inst.fmu.doStep(clock[0], h)
        clock[0] += h
    return {
        "fmpy FMU2Slave.doStep": (lambda: fmpy_step(H),
                                  lambda: fmpy_step(H * (1 + 1e-9 * next(fresh)))),
        "FmuInstance.step": (lambda: inst.step(H),
                             lambda: inst.step(H * (1 + 1e-9 * next(fresh)))),
        "physics alone": (lambda: sub.step(H),
                          lambda: sub.step(H * (1 + 1e-9 * next(fresh)))),
    }


def raw_reader(inst, names):
    """One fmi2GetReal of ``names`` into preallocated ctypes arrays (status checked)."""
    from fmpy.fmi2 import fmi2Real, fmi2ValueReference
    raw, component = inst.fmu._functions["fmi2GetReal"], inst.fmu.component
    vrs = (fmi2ValueReference * len(names))(*(inst.vr(n) for n in names))
    values = (fmi2Real * len(names))()

    def read():
        assert raw(component, vrs, len(names), values) == 0
    return read


def real_outputs(inst) -> list:
    return [v.name for v in inst.description.modelVariables
            if v.causality == "output" and v.type == "Real"]


def patterns(inst, batch: int, repeat: int) -> dict:
    """{label: figure line} of the two patterns of the module doc."""
    outputs = real_outputs(inst)
    read_all, read_tips = raw_reader(inst, outputs), raw_reader(inst, ["z", "zdot"])
    step, read = timing.best_batch_us([lambda: inst.step(H), read_all], batch, repeat)[:2]
    saved, fresh = inst.get_state(), itertools.count(10**6)
    restore, trial_step, trial_read, whole = timing.best_batch_us(
        [lambda: inst.set_state(saved), lambda: inst.step(H * (1 + 1e-9 * next(fresh))),
         read_tips], batch, repeat)
    inst.free_state(saved)
    return {"point": f"communication point of a repeated length: doStep {step:.1f} us + "
                     f"getReal of the {len(outputs)} Real outputs {read:.1f} us = "
                     f"{step + read:.1f} us",
            "trial": f"event-location trial: setFMUstate {restore:.1f} us, doStep of a new "
                     f"length {trial_step:.1f} us, getReal of z and zdot {trial_read:.1f} us; "
                     f"the trial {whole:.1f} us"}


def call_paths(inst, an_input):
    """{label: call} of the reads, of a set of ``an_input`` (None: the FMU has no input)
    and of the state calls."""
    outputs = real_outputs(inst)
    batched_read = raw_reader(inst, outputs)
    saved = inst.get_state()

    def save_and_free():
        inst.free_state(inst.get_state())
    n, vrs = len(outputs), [inst.vr(name) for name in outputs]
    paths = {
        f"getReal of the {n} Real outputs in one call (preallocated ctypes arrays)":
            batched_read,
        f"fmpy FMU2Slave.getReal of the {n} Real outputs": lambda: inst.fmu.getReal(vrs),
    }
    if an_input:
        vr = [inst.vr(an_input)]
        paths[f"fmpy FMU2Slave.setReal of one input ({an_input})"] = \
            lambda: inst.fmu.setReal(vr, [0.0])
    paths["getFMUstate + freeFMUstate (FmuInstance)"] = save_and_free
    paths["setFMUstate (FmuInstance)"] = lambda: inst.set_state(saved)
    return paths


def main(argv=None):
    args = timing.arguments(__doc__, argv, batch=200, repeat=30)
    fmu_dir = ensure_fmus()
    config = load_config(CONFIG)
    params, models = fmu_parameters(config), build_models(config)
    figures, calls, lines = {}, {}, {}

    def measure(fn):
        return timing.best_batch_us([fn], args.batch, args.repeat)[0]
    for key, name in (("driving", "DrivingBeam"), ("piezo", "PiezoBimorph")):
        inst = FmuInstance(fmu_dir / f"{name}.fmu", key, params[key])
        sub = models[key]
        sub.set_initial(0.0, 0.0, 0.0)
        for path, (repeated, new) in step_paths(inst, sub).items():
            figures[(name, path)] = (measure(repeated), measure(new))
        for label, call in call_paths(inst, "f_contact").items():
            calls[(name, label)] = measure(call)
        lines.update({(name, label): line for label, line in
                      patterns(inst, args.batch, args.repeat).items()})
        inst.close()
        # the same beam driven through a_base (a BaseExcitation's output): a defective M
        external = FmuInstance(fmu_dir / f"{name}.fmu", f"{key} (external base)",
                               {**params[key], **EXTERNAL_BASE})
        external.set(a_base=-3.0)
        label = f"{name} (external base, a_base held)"
        fresh = itertools.count(1)
        figures[(label, "FmuInstance.step")] = (
            measure(lambda: external.step(H)),
            measure(lambda: external.step(H * (1 + 1e-9 * next(fresh)))))
        lines[(label, "trial")] = patterns(external, args.batch, args.repeat)["trial"]
        external.close()
    for name, start, an_input in OTHERS:
        inst = FmuInstance(fmu_dir / f"{name}.fmu", name, start(params))
        calls[(name, "FmuInstance.step (1 ms)")] = measure(lambda: inst.step(H))
        for label, call in call_paths(inst, an_input).items():
            calls[(name, label)] = measure(call)
        inst.close()
    for (name, path), (repeated, new) in figures.items():
        print(f"{name}, {path}: repeated step length {repeated:.1f} us, new step length "
              f"{new:.1f} us")
    for (name, _), line in lines.items():
        print(f"{name}, {line}")
    for (name, label), us in calls.items():
        print(f"{name}, {label}: {us:.1f} us")
    return figures, calls, lines


if __name__ == "__main__":
    main()
