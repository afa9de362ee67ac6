"""What the benchmark scripts share: timing on a shared machine, and the bare doStep loop
that a master's cost is compared with."""
import time

from piezofmu.cosim.instance import FmuInstance


def best_of_interleaved(runs, *fns):
    """Best wall time (s) of each function over ``runs`` rounds, the functions alternating
    within each round (a shared machine's load then weighs on all alike); the values of
    the last round."""
    best, values = [float("inf")] * len(fns), [None] * len(fns)
    for _ in range(runs):
        for k, fn in enumerate(fns):
            start = time.perf_counter()
            values[k] = fn()
            best[k] = min(best[k], time.perf_counter() - start)
    return best, values


def best_batch_us(parts, batch: int, repeat: int) -> list:
    """The best mean time (us) over ``repeat`` batches of ``batch`` rounds (on a shared
    machine the best batch is the least disturbed) of a round, one call of each of
    ``parts`` in turn: [each call timed alone, ..., the whole round]. The whole round is
    timed in batches of its own, with no clock inside; each call between two clock reads,
    less what such a pair of reads costs with nothing between (timed in the same batch),
    so that the figures are the calls'. With one part both figures are the whole round's."""
    clock, best = time.perf_counter, [float("inf")] * (len(parts) + 1)
    for _ in range(repeat):
        start = clock()
        for _ in range(batch):
            for part in parts:
                part()
        best[-1] = min(best[-1], (clock() - start) / batch)
        if len(parts) == 1:
            continue
        totals = [0.0] * (len(parts) + 1)       # the last: the pair of clock reads alone
        for _ in range(batch):
            for i, part in enumerate(parts):
                before = clock()
                part()
                totals[i] += clock() - before
            before = clock()
            totals[-1] += clock() - before
        best[:-1] = [min(b, (t - totals[-1]) / batch) for b, t in zip(best, totals[:-1])]
    if len(parts) == 1:
        best[0] = best[-1]
    return [1e6 * b for b in best]


def bare_loop(fmu_dir, fmus, steps: int, h: float) -> float:
    """Wall time (s) of ``steps`` rounds of one doStep of length h on each FMU, nothing else:
    no state saving, event search, output reads or recording. ``fmus``: (FMU name,
    instance name, start values) triples, instantiated (and closed) outside the timing."""
    instances = [FmuInstance(fmu_dir / f"{name}.fmu", instance, params)
                 for name, instance, params in fmus]
    start = time.perf_counter()
    for _ in range(steps):
        for instance in instances:
            instance.step(h)
    wall = time.perf_counter() - start
    for instance in instances:
        instance.close()
    return wall


def recorded_steps(run) -> tuple:
    """(calls, what ``run()`` returned): every doStep that it makes, in order, as (instance
    name, time, h), the calls of a master, rollbacks and event location included (this run
    is not timed)."""
    calls, step = [], FmuInstance.step

    def recording(instance, h):
        calls.append((instance.name, instance.time, h))
        step(instance, h)
    FmuInstance.step = recording
    try:
        value = run()
    finally:
        FmuInstance.step = step
    return calls, value


def replay(fmu_dir, fmus, calls) -> float:
    """Wall time (s) of the doSteps ``calls`` ((instance name, time, h), from
    ``recorded_steps``) on fresh instances, in that order and nothing else: no state saving
    or restoring, output reads or recording (the FMUs take each call's time as the
    communication point, so the lengths, and the propagators they cache, are the run's)."""
    instances = {instance: FmuInstance(fmu_dir / f"{name}.fmu", instance, params)
                 for name, instance, params in fmus}
    plan = [(instances[name], t, h) for name, t, h in calls if name in instances]
    start = time.perf_counter()
    for instance, t, h in plan:
        instance.time = t
        instance.step(h)
    wall = time.perf_counter() - start
    for instance in instances.values():
        instance.close()
    return wall


def arguments(doc: str, argv=None, **defaults):
    """The script's options ``--name value``, typed and defaulted by ``defaults``."""
    import argparse
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    for name, default in defaults.items():
        parser.add_argument(f"--{name}", type=type(default), default=default)
    return parser.parse_args(argv)
