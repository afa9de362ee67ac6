import itertools, pathlib, time
from piezofmu.cosim.instance import FmuInstance
from piezofmu.packaging.cache import ensure_fmus
from piezofmu.run.config import load_config
from piezofmu.run.wiring import fmu_parameters
H = 1e-3
config = load_config(pathlib.Path("benchmarks/impact_rich.toml"))
fmu_dir = ensure_fmus(); params = fmu_parameters(config)
inst = FmuInstance(fmu_dir / "DrivingBeam.fmu", "driving", params["driving"])
fresh = itertools.count(1); t = [0.0]
def step(h):
    inst.fmu.doStep(t[0], h); t[0] += h
for _ in range(50): step(H)
bw = bc = 1e9
for _ in range(10):
    w, c = time.perf_counter(), time.process_time()
    for _ in range(100): step(H * (1 + 1e-9 * next(fresh)))
    bw = min(bw, (time.perf_counter() - w) * 1e4); bc = min(bc, (time.process_time() - c) * 1e4)
print(f"new length: wall {bw:.1f} us, cpu {bc:.1f} us")
