"""Where a new-length step's time goes, numpy vs fixed-order products (CPU time, one process)."""
import ctypes, itertools, pathlib, time, collections
from piezofmu.fmi import shim
from piezofmu.physics import exact
from piezofmu.run.config import load_config
from piezofmu.run.wiring import build_models
lib = ctypes.PyDLL("fmu_sources/shim/linux64/status_shim.so")
shim.shim_library = lambda slave: lib
clock = time.perf_counter_ns
spent = collections.Counter()
mode = [None]
def timed(name, fn):
    def wrapper(*a, **k):
        s = clock(); r = fn(*a, **k); spent[mode[0], name] += clock() - s; return r
    return wrapper
for name in ("_spectral_grams", "_spectral_transition", "integrals", "advance_lazily"):
    setattr(exact.ExactLTI, name, timed(name, getattr(exact.ExactLTI, name)))
subs = {}
for fixed in (False, True):
    sub = build_models(load_config(pathlib.Path("benchmarks/impact_rich.toml")))["driving"]
    sub.set_initial(0.0, 0.0, 0.0)
    if fixed:
        sub.lti.use_fixed_order(timed("products", shim.fixed_order_products(None, sub.size, len(sub.lti.form_names))))
    subs[fixed] = sub
fresh = itertools.count(1)
for r in range(20):
    for fixed, sub in subs.items():
        mode[0] = fixed
        s = clock()
        for _ in range(200):
            sub.step(1e-3 * (1 + 1e-9 * next(fresh)))
        spent[fixed, "step"] += clock() - s
for key in sorted(spent, key=str):
    print(key, f"{spent[key] / 4000 / 1e3:.1f} us per step")
