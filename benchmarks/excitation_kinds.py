"""Model I for 1 s under each excitation kind; prints wall time, steps and impacts.

    python benchmarks/excitation_kinds.py [--stop 1.0]

examples/model1_bounce.toml (2 mm, 7.96 Hz): the internal sine; a record of that sine
sampled every 0.2 ms (the master ends a step on every sample); a 4-12 Hz chirp; 5-15 Hz
random acceleration (20 (m/s^2)^2/Hz, samples every 3.3 ms). The kinds other than sine run
the BaseExcitation FMU and feed a_base to the beams as a first-order hold; their beams step
with the augmented (defective, polynomial-input) propagator, evaluated by the block
exponential instead of the spectral formula.
"""
import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from piezofmu.packaging.cache import ensure_fmus
from piezofmu.run.config import load_config
from piezofmu.run.simulation import simulate

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "model1_bounce.toml"
SINE = {"excitation.amplitude_m": None, "excitation.frequency_hz": None}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--stop", type=float, default=1.0)
    args = p.parse_args(argv)
    fmu_dir = ensure_fmus()
    w = 2 * math.pi * 7.96
    with tempfile.TemporaryDirectory() as tmp:
        record = Path(tmp) / "sine.csv"
        t = np.arange(0.0, 80 / 7.96 + 1e-4, 2e-4)
        np.savetxt(record, np.c_[t, -0.002 * w * w * np.sin(w * t)], delimiter=",",
                   header="time,acceleration", comments="")
        cases = {
            "sine": {},
            "record (sine, 0.2 ms)": {**SINE, "excitation.kind": "record",
                                      "excitation.record_file": str(record)},
            "chirp 4-12 Hz": {**SINE, "excitation.kind": "chirp", "excitation.start_hz": 4.0,
                              "excitation.stop_hz": 12.0, "excitation.duration_s": args.stop,
                              "excitation.amplitude_m": 0.002},
            "random 5-15 Hz": {**SINE, "excitation.kind": "random",
                               "excitation.psd_m2_per_s4_per_hz": 20.0,
                               "excitation.band_hz": [5.0, 15.0],
                               "excitation.duration_s": args.stop},
        }
        print(f"{'kind':<24}{'wall (s)':>10}{'steps':>8}{'impacts':>9}{'avg power (W)':>15}")
        for label, overrides in cases.items():
            config = load_config(EXAMPLE, {"simulation.stop_time_s": args.stop, **overrides})
            start = time.perf_counter()
            result = simulate(config, fmu_dir=fmu_dir)
            wall = time.perf_counter() - start
            print(f"{label:<24}{wall:>10.2f}{result.statistics['communication_steps']:>8d}"
                  f"{result.impacts.size:>9d}{result.average_power_w:>15.4g}")


if __name__ == "__main__":
    main()
