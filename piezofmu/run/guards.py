"""Checks that keep a run's numbers honest: before it (initial state, output size, suspect
settings), during it (every state finite) and after it (the energy ledger closes).

Errors before a run are ``ConfigError`` naming the keys; a non-finite state during it is
``NonFiniteState`` naming the quantity and the time; what is suspect but allowed is a
warning string (``summary.json`` ``warnings`` and stderr).
"""
import math
from operator import itemgetter

from ..cosim.contact import gap
from ..cosim.master import Settings
from ..physics.ledger import TOLERANCE, Ledger
from .config import ConfigError

#: m: a gap this far below zero at the start is an overlap (the master's gap tolerance)
OVERLAP_TOLERANCE = Settings.gap_tolerance
#: default limit on the files a run or a sweep writes (``--max-output-gb``)
DEFAULT_MAX_OUTPUT_GB = 1.0
#: bytes per value written (CSV, repr of a float, with its separator)
_BYTES_PER_VALUE = 24
_TIMESERIES_COLUMNS = 12
#: bytes per sweep row (index, two axes, results, error)
_BYTES_PER_SWEEP_ROW = 10 * _BYTES_PER_VALUE


class NonFiniteState(RuntimeError):
    """A quantity of the co-simulation became NaN or infinite."""


# --- before a run -------------------------------------------------------------------------

def initial_gap(config: dict) -> float:
    """g(0) = piezo_z_m - driving_z_m + contact.gap_m (m)."""
    ini = config["initial"]
    return gap(ini["driving_z_m"], ini["piezo_z_m"], config["contact"]["gap_m"])


def check_initial_state(config: dict, models: dict):
    """Refuse an initial state on the wrong side of the contact (ConfigError).

    bounce: the tips may never overlap (g < 0). controlled: not while the controller is
    engaged at the start (base at zb(0)); disengaged, the tips pass beside each other and
    contact waits until the gap opens (the master's wrong-side rule). pluck: the driving tip
    passes the bimorph's tip in both directions, so either side is an approach side; the
    master arms the contact only in the stroke that approaches (no check needed).
    ``models``: the config's ``wiring.checked_models`` (the base motion and the controller).
    """
    mode, gap = config["contact"]["mode"], initial_gap(config)
    if mode == "pluck" or gap >= -OVERLAP_TOLERANCE:
        return
    zb0, _ = models["base"].motion(0.0)
    if mode == "controlled" and not models["controller"].engaged(zb0):
        return
    ini = config["initial"]
    where = " while the controller is engaged at the start" if mode == "controlled" else ""
    raise ConfigError(
        f"initial state overlaps the tips by {-gap:.6g} m{where}: [initial] piezo_z_m "
        f"({ini['piezo_z_m']!r}) - driving_z_m ({ini['driving_z_m']!r}) + contact.gap_m "
        f"({config['contact']['gap_m']!r}) must be >= 0 (the driving tip starts below the "
        f"bimorph's tip)")


def output_estimate(config: dict) -> tuple[int, int]:
    """(rows, bytes) of the timeseries at the output grid alone (events add more)."""
    sim = config["simulation"]
    rows = math.floor(sim["stop_time_s"] / sim["output_interval_s"]) + 1
    return rows, rows * _TIMESERIES_COLUMNS * _BYTES_PER_VALUE


def _limit(max_output_gb, name: str = "--max-output-gb") -> float:
    gb = DEFAULT_MAX_OUTPUT_GB if max_output_gb is None else float(max_output_gb)
    if not (math.isfinite(gb) and gb > 0.0):
        raise ConfigError(f"{name} must be a number > 0, got {max_output_gb!r}")
    return gb


def check_output_size(config: dict, max_output_gb=None):
    """Refuse a run whose timeseries would exceed ``max_output_gb`` (default 1 GB)."""
    gb = _limit(max_output_gb)
    rows, size = output_estimate(config)
    if size > gb * 1e9:
        raise ConfigError(
            f"simulation.stop_time_s / simulation.output_interval_s give {rows:.4g} rows "
            f"(about {size / 1e9:.3g} GB), above the limit of {gb:g} GB: "
            f"raise simulation.output_interval_s, shorten the run, or raise --max-output-gb")


def check_sweep_size(points: int, max_output_gb=None, cli: bool = False):
    """Refuse a sweep of more points than a results file of ``max_output_gb`` holds. The
    message names what the caller gave: ``run_sweep``'s parameters, or with ``cli`` the
    command's options (``piezofmu sweep`` checks before it calls run_sweep)."""
    points_name, limit_name = ("--points", "--max-output-gb") if cli else \
        ("axes", "max_output_gb")
    gb = _limit(max_output_gb, limit_name)
    size = points * _BYTES_PER_SWEEP_ROW
    if size > gb * 1e9:
        raise ConfigError(
            f"{points_name}: {points:.4g} sweep points (sweep.csv about {size / 1e9:.3g} GB, "
            f"one simulation each) exceed the limit of {gb:g} GB: fewer points, or raise "
            f"{limit_name}")


def config_warnings(config: dict, models: dict) -> list[str]:
    """What is allowed but may mislead: said in ``warnings`` rather than refused.
    ``models``: the config's ``wiring.structural_models``."""
    out = []
    if not config["piezo"]["backward_coupling"]:
        out.append(BACKWARD_COUPLING_WARNING)
    sim = config["simulation"]
    step = min(sim["max_step_s"], sim["output_interval_s"])
    if config["contact"]["mode"] == "pluck":
        period = 2.0 * math.pi / models["driving"].natural_frequency
        if step > 0.5 * period:
            out.append(f"simulation.max_step_s = {step:g} s is longer than half the driving "
                       f"beam's period ({0.5 * period:.3g} s): two stroke reversals inside "
                       f"one step, and the plucks they re-arm, are missed")
    return out


BACKWARD_COUPLING_WARNING = (
    "piezo.backward_coupling = false: the load draws no energy from the mechanics, so the "
    "harvested energy is an upper bound and the energy ledger does not close")


# --- during a run -------------------------------------------------------------------------

class FiniteWatch:
    """Called after every communication step: raises NonFiniteState at the first
    quantity that is NaN or infinite. ``watched`` maps a label ('piezo') to
    (FmuInstance, variable names)."""

    def __init__(self, watched: dict):
        self.watched = [(label, instance, tuple(names), instance.slots(*names))
                        for label, (instance, names) in watched.items()]
        # (batched read, getter of the watched values): one C-level pick per FMU
        self._picks = [(instance.read, itemgetter(*slots, *slots[:1]))
                       for _, instance, _, slots in self.watched if slots]

    def __call__(self, time: float):
        # one test for all: a sum is finite when every term is (an overflow of finite
        # terms, or a slot picked twice, is told apart in ``_name``)
        total = 0.0
        for read, pick in self._picks:
            total += sum(pick(read()))
        if not math.isfinite(total):
            self._name(time)

    def _name(self, time: float):
        for label, instance, names, slots in self.watched:
            values = instance.read()
            for name, slot in zip(names, slots):
                if not math.isfinite(values[slot]):
                    raise NonFiniteState(f"{label}.{name} became {values[slot]!r} at "
                                         f"t = {time:.12g} s")


# --- after a run --------------------------------------------------------------------------

def run_ledger(final: dict, initial_stored: float, harvested: float) -> Ledger:
    """Totals over both beams from ``summary['energy_ledger']`` ({'driving.work_base': ...})
    and the stored energy at the start (J)."""
    def both(name):
        return final[f"driving.{name}"] + final[f"piezo.{name}"]
    return Ledger(work_base=both("work_base"), work_contact=both("work_contact"),
                  stored_change=both("energy_stored") - initial_stored,
                  dissipated=both("energy_dissipated"), harvested=harvested)


def ledger_warnings(ledger: Ledger, backward_coupling: bool) -> list[str]:
    """Warnings for a ledger that is not finite, does not close or shows contact making
    energy (tolerance ``physics.ledger.TOLERANCE``, relative to its largest term)."""
    terms = (ledger.work_base, ledger.work_contact, ledger.stored_change, ledger.dissipated,
             ledger.harvested)
    if not all(math.isfinite(term) for term in terms):
        return ["energy ledger is not finite"]
    out = []
    if ledger.contact_creates_energy():
        out.append(f"the contact did {ledger.work_contact:.6g} J of net work on the tips "
                   f"(it can only take energy): the impacts are wrong")
    if backward_coupling and not ledger.closes():
        out.append(f"energy ledger does not close: imbalance {ledger.residual:.6g} J "
                   f"({ledger.relative(ledger.residual):.3g} of the largest term, "
                   f"tolerance {TOLERANCE:g})")
    return out
