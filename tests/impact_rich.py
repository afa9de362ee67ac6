"""Issue 13's impact-rich run (benchmarks/impact_rich.toml) shortened to 0.4 s (20 impacts),
and its exact impact times: shared by test_performance_paths.py and test_prediction.py."""
from pathlib import Path

import numpy as np

from piezofmu.analysis.system import CoupledSystem
from piezofmu.analysis.trajectory import EventSimulation
from piezofmu.run.config import load_config
from piezofmu.run.simulation import simulate

IMPACT_RICH = Path(__file__).resolve().parent.parent / "benchmarks" / "impact_rich.toml"
STOP = 0.4


def short_config(**overrides):
    return load_config(IMPACT_RICH, {"simulation.stop_time_s": STOP, **overrides})


def run(fmu_dir, config):
    result = simulate(config, fmu_dir=fmu_dir, progress=False)
    assert result.error is None, result.error
    return result


def assert_exact_impact_times(result):
    """The impacts of ``result`` (the short run) are those of the exact event-driven
    reference (matrix exponentials of the coupled flow, the gap's zeros found on that
    analytic function): the issue's measure, the first 10, within 1e-13 s (measured
    2e-15 s), and all 20 within 1e-12 s (later ones drift by the motion's sensitivity to
    rounding: measured 1.0e-13 s by the 20th)."""
    system = CoupledSystem(short_config())
    exact = EventSimulation(system).run(system.from_tips(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                                        0.0, STOP)
    ours = result.impacts["t"]
    ref = np.array([i["t"] for i in exact.impacts])
    assert len(ours) == len(ref) >= 10
    assert np.max(np.abs(ours[:10] - ref[:10])) < 1e-13
    assert np.max(np.abs(ours - ref)) < 1e-12
