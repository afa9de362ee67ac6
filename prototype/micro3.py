import ctypes, timeit, itertools, pathlib
from piezofmu.fmi import shim
from piezofmu.run.config import load_config
from piezofmu.run.wiring import build_models
lib = ctypes.PyDLL("/work/wt/i13s/fmu_sources/shim/linux64/status_shim.so")
shim.shim_library = lambda slave: lib
H = 1e-3
subs = {}
for fixed in (False, True):
    sub = build_models(load_config(pathlib.Path("benchmarks/impact_rich.toml")))["driving"]
    sub.set_initial(0.0, 0.0, 0.0)
    if fixed:
        sub.lti.use_fixed_order(shim.fixed_order_products(None, sub.size, len(sub.lti.form_names)))
    subs[fixed] = sub
fresh = itertools.count(1)
best = {}
for r in range(12):
    for fixed, sub in subs.items():
        t = timeit.timeit(lambda: sub.step(H * (1 + 1e-9 * next(fresh))), number=300) / 300 * 1e6
        best[fixed, "new"] = min(best.get((fixed, "new"), 1e9), t)
        t = timeit.timeit(lambda: sub.step(H), number=1000) / 1000 * 1e6
        best[fixed, "rep"] = min(best.get((fixed, "rep"), 1e9), t)
print(best)
import cProfile, pstats, io
for fixed, sub in subs.items():
    pr = cProfile.Profile(); pr.enable()
    for _ in range(3000): sub.step(H * (1 + 1e-9 * next(fresh)))
    pr.disable(); s = io.StringIO(); pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(8); print(fixed, s.getvalue()[-1500:])
