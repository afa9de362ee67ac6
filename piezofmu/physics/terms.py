"""Sums of terms: the one home of the operations of a beam's outputs.

A table of sums describes values over a vector w: each sum is a list of terms (op, i, j, c)
added left to right from the first, and the value of the k-th sum is appended to w (so a
sum may use the sums before it). The ops:

- 0: c w_i
- 1: c w_i w_j  (that is (c w_i) w_j)
- 2: w_i w_j / c
- 3: c

``BeamSubsystem.outputs`` evaluates its table through ``compile_sums`` (Python code made
once per model, as fast as written by hand), and the status shim's armed step
(fmu_sources/shim/status_shim.c, ``term_value``) evaluates the same table in C: the same
operations in the same order, so the same bits (products, not **: a Python float's **
raises OverflowError where * gives inf).
"""

_OPS = ("c{k} * w{i}", "c{k} * w{i} * w{j}", "w{i} * w{j} / c{k}", "c{k}")


def term_count(sums) -> int:
    """The number of terms of a table of sums."""
    return sum(len(terms) for terms in sums)


def compile_sums(inputs: int, sums, picks):
    """``f(w_0, ..., w_{inputs-1}) -> tuple of w[p] for p in picks`` evaluating ``sums``
    (module doc) over w = [the inputs, the sums...]."""
    constants, lines = [], []
    for e, terms in enumerate(sums):
        parts = []
        for op, i, j, c in terms:
            parts.append(_OPS[op].format(k=len(constants), i=i, j=j))
            constants.append(float(c))
        lines.append(f"        w{inputs + e} = {' + '.join(parts)}")
    arguments = ", ".join(f"w{i}" for i in range(inputs))
    names = ", ".join(f"c{k}" for k in range(len(constants)))
    source = (f"def make({names}):\n    def evaluate({arguments}):\n" + "\n".join(lines)
              + f"\n        return ({''.join(f'w{p}, ' for p in picks)})\n    return evaluate\n")
    namespace = {}
    exec(compile(source, "<piezofmu.physics.terms>", "exec"), namespace)
    return namespace["make"](*constants)
