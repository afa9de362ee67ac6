"""benchmarks/timing.py's figures, on a clock whose every read costs 1 us: each call's
figure is the call's time, the whole round's has no clock read inside it."""
import importlib.util
from pathlib import Path

import pytest

_SPEC = importlib.util.spec_from_file_location(
    "benchmark_timing", Path(__file__).resolve().parents[1] / "benchmarks" / "timing.py")
timing = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(timing)


class Clock:
    """Simulated time (s): a read returns it, then costs 1 us; ``spend`` is a call's."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        now, self.now = self.now, self.now + 1e-6
        return now

    def spend(self, us):
        return lambda: setattr(self, "now", self.now + us * 1e-6)


def test_best_batch_us_times_the_calls_and_a_round_without_inner_clocks(monkeypatch):
    clock = Clock()
    monkeypatch.setattr(timing.time, "perf_counter", clock)
    batch = 4
    calls = timing.best_batch_us([clock.spend(10), clock.spend(100)], batch, repeat=3)
    # the whole round: the two calls, and the two reads around the batch spread over it
    assert calls == pytest.approx([10, 100, 110 + 1 / batch], rel=1e-9)
    alone = timing.best_batch_us([clock.spend(10)], batch, repeat=3)
    assert alone == pytest.approx([10 + 1 / batch] * 2, rel=1e-9)
