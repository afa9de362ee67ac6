import ctypes, timeit, numpy as np
from piezofmu.fmi import shim
# load the prebuilt shim as a PyDLL and build the closure by hand
lib = ctypes.PyDLL("/work/wt/i13s/fmu_sources/shim/linux64/status_shim.so")
shim.shim_library = lambda slave: lib
products = shim.fixed_order_products(None, 6, 3)
rng = np.random.default_rng(0)
phi, grams, y = rng.standard_normal((6, 6)), rng.standard_normal((18, 6)), rng.standard_normal(6)
buf = np.empty(18); rows = buf.reshape(3, 6)
def numpy_way():
    y1 = phi.dot(y); grams.dot(y, buf); return y1, rows.dot(y).tolist()
for name, fn in (("numpy dots", numpy_way), ("fixed-order ctypes", lambda: products(phi, grams, y)),
                 ("fixed, integrals only", lambda: products(None, grams, y))):
    t = min(timeit.repeat(fn, number=20000, repeat=7)) / 20000 * 1e6
    print(f"{name}: {t:.2f} us")
phis = [rng.standard_normal((6, 6)) for _ in range(2)]
it = iter(range(10**9))
def alternate():
    k = next(it) & 1
    products(phis[k], None, y)
def alt2():
    products(phi, None, y); products(None, grams, y)
for name, fn in (("alternating phi", alternate), ("phi-only then grams-only", alt2), ("ctypes.data", lambda: phi.ctypes.data)):
    t = min(timeit.repeat(fn, number=20000, repeat=5)) / 20000 * 1e6
    print(f"{name}: {t:.2f} us")
