"""Fuzz (hypothesis): configs drawn from the schema's ranges, starting states included.

Run by tests/test_fuzz_configs.py in a fresh process with a time limit (``python
tests/fuzz_configs.py FMU_DIR WORK_DIR``): a config that makes a run spin fails the test
with that config (WORK_DIR/last_config.json) instead of stalling the suite.

Every drawn config either fails to load with a ConfigError, or runs; a run that ends
without an error has finite numbers, a strict-JSON summary, a contact that took energy
(never gave it) and an energy ledger that closes, or says in ``warnings`` that it does not.
Bounded runtime: short runs (``simulation`` keys drawn from a shorter range, documented
below), few examples.
"""
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import piezofmu  # noqa: F401  (first: it limits BLAS threads before numpy loads)
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from piezofmu.physics.ledger import TOLERANCE
from piezofmu.run import guards
from piezofmu.run.config import LUMPED_VALUE, REQUIRED, SCHEMA, ConfigError, validate
from piezofmu.run.simulation import simulate

#: the [simulation] section is drawn from a sub-range so that an example takes ~1 s:
#: the run length and the output/step grid set the cost, not the physics
SHORT = {"stop_time_s": (0.005, 0.05), "output_interval_s": (5e-4, 5e-3),
         "max_step_s": (1e-4, 1e-3)}
FMU_DIR = WORK = None
#: draw within a bound this wide on a log scale (it spans decades)
_LOG_SPAN = 100.0


def _number(key, low_high=None):
    low, high = low_high or (key.low, key.high)
    if key.open_low and low == 0.0 or (low > 0.0 and high / low > _LOG_SPAN):
        low = max(low, high * 1e-12)
        return st.floats(math.log(low), math.log(high)).map(
            lambda x: min(max(math.exp(x), low), high))
    return st.floats(low, high, exclude_min=key.open_low, exclude_max=key.open_high)


@st.composite
def configs(draw):
    raw = {}
    for section, keys in SCHEMA.items():
        table = {}
        source = draw(st.sampled_from(["values", "geometry"]))
        for name, key in keys.items():
            if section == "output" or (section == "excitation"
                                       and name not in ("amplitude_m", "frequency_hz")):
                continue        # defaults: a sine base motion, CSV output of every row
            if key.kind not in (float, bool, str) or (key.kind is str and not key.choices):
                continue
            if name == "parameters_from":
                table[name] = source
            elif key.kind is bool:
                table[name] = draw(st.booleans())
            elif key.kind is str:
                table[name] = draw(st.sampled_from(key.choices))
            elif section == "simulation" and name in SHORT:
                table[name] = draw(_number(key, SHORT[name]))
            elif key.default in (REQUIRED, LUMPED_VALUE) or section == "excitation" \
                    or draw(st.booleans()):
                table[name] = draw(_number(key))
        raw[section] = table
    # a slider crank that closes (rod_length >= crank_radius + |crank_offset|), mostly
    ctl = raw["controller"]
    if draw(st.integers(0, 3)):
        ctl["rod_length_m"] = min(ctl.get("crank_radius_m", 1e-3)
                                  + abs(ctl.get("crank_offset_m", 0.0))
                                  + ctl.get("rod_length_m", 0.0), 1.0)
    # starting states near the contact, on both sides, as well as anywhere in range
    if draw(st.booleans()):
        ini, gap = raw["initial"], raw["contact"]["gap_m"]
        ini["driving_z_m"] = ini["piezo_z_m"] + gap + draw(st.floats(-2e-3, 2e-3))
    return raw


def _no_constant(name):
    raise AssertionError(f"{name} in summary.json")


def _finite(value) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(_finite(v) for v in value.values())
    if isinstance(value, list):
        return all(_finite(v) for v in value)
    return True


@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(raw=configs())
def no_silent_wrong_numbers(raw):
    try:
        config = validate(raw)
    except ConfigError as error:
        assert str(error) and "\n" not in str(error)
        return
    assert guards.initial_gap(config) >= -guards.OVERLAP_TOLERANCE or \
        config["contact"]["mode"] != "bounce"
    (WORK / "last_config.json").write_text(json.dumps(raw))
    out = Path(tempfile.mkdtemp(prefix="fuzz-", dir=WORK))
    started = time.perf_counter()
    result = simulate(config, out_dir=out, fmu_dir=FMU_DIR, progress=False)
    print(f"{time.perf_counter() - started:.2f} s {config['contact']['mode']} "
          f"error={result.error}", flush=True)
    s = result.summary
    written = json.loads((out / "summary.json").read_text(),
                         parse_constant=_no_constant)
    assert written["complete"] is (result.error is None)
    if result.error is not None:
        assert "\n" not in result.error
        return
    assert _finite(s), s
    assert all(np.isfinite(values).all() for name, values in result.timeseries.items()
               if name != "event")
    if config["contact"]["mode"] == "bounce":
        # the tips never overlap beyond what the event tolerance allows at their speed
        ts = result.timeseries
        gap = ts["piezo.z"] - ts["driving.z"] + config["contact"]["gap_m"]
        speed = np.abs(ts["piezo.zdot"] - ts["driving.zdot"]).max()
        floor = 1e-9 + 2.0 * config["simulation"]["event_tolerance_s"] * speed
        assert gap.min() >= -floor, (gap.min(), floor)
    ledger = guards.run_ledger(s["energy_ledger"], s["energy_ledger"]["initial_stored_j"],
                               s["energy_j"])
    said = " ".join(s["warnings"])
    # no energy out of the contact, and a ledger that closes, or a warning that says not
    assert not ledger.contact_creates_energy() or "contact did" in said
    if config["piezo"]["backward_coupling"]:
        assert ledger.relative(ledger.residual) <= TOLERANCE or "does not close" in said
    else:
        assert guards.BACKWARD_COUPLING_WARNING in s["warnings"]


if __name__ == "__main__":
    FMU_DIR, WORK = Path(sys.argv[1]), Path(sys.argv[2])
    no_silent_wrong_numbers()
    print("fuzz: all examples passed")
