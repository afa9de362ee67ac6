"""A/B of the doStep patterns the prototype changes (run from each tree)."""
import itertools, sys
sys.path.insert(0, "benchmarks")
import timing
from piezofmu.cosim.instance import FmuInstance
from piezofmu.packaging.cache import ensure_fmus
from piezofmu.run.config import load_config
from piezofmu.run.wiring import fmu_parameters
import pathlib
H = 1e-3
fmu_dir = ensure_fmus()
params = fmu_parameters(load_config(pathlib.Path("benchmarks/impact_rich.toml")))
out = []
for key, name in (("driving", "DrivingBeam"), ("piezo", "PiezoBimorph")):
    inst = FmuInstance(fmu_dir / f"{name}.fmu", key, params[key])
    fresh = itertools.count(1)
    clock = [0.0]
    def fmpy_step(h):
        inst.fmu.doStep(clock[0], h); clock[0] += h
    vr = [inst.vr("f_contact")]
    saved = inst.get_state()
    def with_set():
        inst.fmu.setReal(vr, [0.0]); inst.step(H)
    def with_save():
        inst.free_state(inst.get_state()); inst.step(H)
    f = lambda fn: timing.best_batch_us([fn], 100, 10)[0]
    r = {"fmpy doStep repeated": f(lambda: fmpy_step(H)),
         "FmuInstance.step repeated": f(lambda: inst.step(H)),
         "FmuInstance.step new length": f(lambda: inst.step(H * (1 + 1e-9 * next(fresh)))),
         "setReal f_contact + step repeated": f(with_set),
         "getFMUstate+free + step repeated": f(with_save),
         "trial: setFMUstate + step new": f(lambda: (inst.set_state(saved), inst.step(H * (1 + 1e-9 * next(fresh))))),
         }
    out.append(name + ": " + ", ".join(f"{k} {v:.1f}" for k, v in r.items()))
    inst.close()
print("\n".join(out))
