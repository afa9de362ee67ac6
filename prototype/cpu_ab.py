"""CPU-time A/B (the machine is loaded: CPU time of this process, best of batches)."""
import itertools, pathlib, sys, time
from piezofmu.cosim.instance import FmuInstance
from piezofmu.packaging.cache import ensure_fmus
from piezofmu.run.config import load_config
from piezofmu.run.simulation import simulate
from piezofmu.run.wiring import fmu_parameters
H = 1e-3
clock = time.process_time
def best(fn, batch=200, repeat=15):
    b = 1e9
    for _ in range(repeat):
        s = clock()
        for _ in range(batch): fn()
        b = min(b, (clock() - s) / batch * 1e6)
    return b
config = load_config(pathlib.Path("benchmarks/impact_rich.toml"))
fmu_dir = ensure_fmus(); params = fmu_parameters(config)
out = []
for key, name in (("driving", "DrivingBeam"), ("piezo", "PiezoBimorph")):
    inst = FmuInstance(fmu_dir / f"{name}.fmu", key, params[key])
    fresh = itertools.count(1); t = [0.0]
    def fmpy_step(h):
        inst.fmu.doStep(t[0], h); t[0] += h
    vr = [inst.vr("f_contact")]; saved = inst.get_state()
    r = {"fmpy doStep repeated": best(lambda: fmpy_step(H)),
         "FmuInstance.step repeated": best(lambda: inst.step(H)),
         "fmpy doStep new length": best(lambda: fmpy_step(H * (1 + 1e-9 * next(fresh))), 100),
         "setReal(f_contact) + step": best(lambda: (inst.fmu.setReal(vr, [0.0]), inst.step(H))),
         "getFMUstate+free + step": best(lambda: (inst.free_state(inst.get_state()), inst.step(H))),
         "setFMUstate + step new length": best(lambda: (inst.set_state(saved), inst.step(H * (1 + 1e-9 * next(fresh)))), 100)}
    out.append(name + ": " + ", ".join(f"{k} {v:.1f}" for k, v in r.items()))
    inst.close()
simulate(config, progress=False)
sim = 1e9
for _ in range(5):
    s = clock(); simulate(config, progress=False); sim = min(sim, clock() - s)
out.append(f"impact-rich simulate(): {sim * 1e3:.0f} ms CPU (best of 5)")
print("\n".join(out))
