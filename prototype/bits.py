"""Armed C steps vs Python steps: same bits? (prototype check)"""
import sys
from piezofmu.cosim.instance import FmuInstance
from piezofmu.packaging.cache import ensure_fmus
from piezofmu.run.config import load_config
from piezofmu.run.wiring import fmu_parameters
import pathlib
CONFIG = pathlib.Path("benchmarks/impact_rich.toml")
fmu_dir = ensure_fmus()
params = fmu_parameters(load_config(CONFIG))
H = 1e-3
for key, name in (("driving", "DrivingBeam"), ("piezo", "PiezoBimorph")):
    runs = []
    for mode in ("armed", "python", "mixed"):
        inst = FmuInstance(fmu_dir / f"{name}.fmu", key, params[key])
        outs = [v.name for v in inst.description.modelVariables if v.causality == "output" and v.type == "Real"]
        rows = []
        t = 0.0
        for k in range(3000):
            if mode == "python" or (mode == "mixed" and k % 7 == 3):
                inst.fmu.setReal([inst.vr("f_contact")], [0.0])    # disarms: the next step is Python's
            if mode == "mixed" and k % 11 == 5:
                inst.free_state(inst.get_state())                 # a sync that keeps it armed
            if k == 1500:
                inst.fmu.setReal([inst.vr("impulse")], [1e-4])
            inst.fmu.doStep(t, H)
            t += H
            rows.append(tuple(inst.fmu.getReal([inst.vr(n) for n in outs])))
        s = inst.get_state()
        import ctypes
        rows.append(tuple(inst.fmu.getReal([inst.vr(n) for n in outs])))
        inst.free_state(s)
        inst.close()
        runs.append(rows)
    same = [runs[0] == r for r in runs[1:]]
    print(name, "armed == python:", same[0], " armed == mixed:", same[1], runs[0][-1][:3])
    if not all(same):
        for i, (a, b) in enumerate(zip(runs[0], runs[1])):
            if a != b:
                print(" first difference at step", i, a, b); break
