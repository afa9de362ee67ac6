import ctypes, numpy as np, timeit
lib = ctypes.CDLL("/tmp/i13s/seq.so")
P = ctypes.POINTER(ctypes.c_double)
rng = np.random.default_rng(1)
for n, rows in ((6,6),(6,24),(8,8),(8,32)):
    bad = {"dot":0,"mulsum":0,"matmul":0}
    for _ in range(2000):
        a = rng.standard_normal((rows,n))*10**rng.uniform(-5,5,(rows,n)); y = rng.standard_normal(n)*10**rng.uniform(-5,5,n)
        out = np.empty(rows)
        lib.matvec(a.ctypes.data_as(P), y.ctypes.data_as(P), out.ctypes.data_as(P), rows, n)
        bad["dot"] += not np.array_equal(a.dot(y), out)
        bad["mulsum"] += not np.array_equal((a*y).sum(1), out)
        bad["matmul"] += not np.array_equal(a@y, out)
    print(n, rows, bad)
a = rng.standard_normal((6,6)); y = rng.standard_normal(6); g = rng.standard_normal((24,6))
for stmt in ("a.dot(y)", "(a*y).sum(1)", "np.add.reduce(a*y, 1)", "np.multiply(a,y,out=buf); buf.sum(1)", "g.dot(y)", "(g*y).sum(1)"):
    buf = np.empty((6,6))
    t = min(timeit.repeat(stmt, globals=globals(), number=20000, repeat=5))/20000*1e6
    print(f"{stmt}: {t:.2f} us")
