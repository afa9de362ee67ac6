import ctypes, timeit, itertools, pathlib
from piezofmu.fmi import shim
from piezofmu.run.config import load_config
from piezofmu.run.wiring import build_models
lib = ctypes.PyDLL("/work/wt/i13s/fmu_sources/shim/linux64/status_shim.so")
shim.shim_library = lambda slave: lib
models = build_models(load_config(pathlib.Path("benchmarks/impact_rich.toml")))
H = 1e-3
for fixed in (False, True, False, True):
    sub = models["driving"]; sub.set_initial(0.0, 0.0, 0.0)
    sub.lti._fixed = None
    if fixed:
        sub.lti.use_fixed_order(shim.fixed_order_products(None, sub.size, len(sub.lti.form_names)))
    fresh = itertools.count(1)
    rep = min(timeit.repeat(lambda: sub.step(H), number=2000, repeat=5)) / 2000 * 1e6
    new = min(timeit.repeat(lambda: sub.step(H * (1 + 1e-9 * next(fresh))), number=500, repeat=5)) / 500 * 1e6
    print(f"fixed={fixed}: repeated {rep:.1f} us, new {new:.1f} us")
