"""Periodic impact motions of the harvester: the coupled exact flow, periodic orbits by
Newton on the impact map, their stability (saltation matrices), admissibility,
pseudo-arclength continuation in frequency with bifurcation detection, and average power.

Modules: ``system`` (combined linear flow and reset), ``trajectory`` (event-driven exact
simulation), ``orbits``, ``stability``, ``admissibility``, ``continuation``, ``power``.
"""


def periodic_orbit(config, frequency_hz: float, period: int = 1, impacts: int | None = None):
    """The admissible period-``period`` orbit with ``impacts`` impacts per period (default:
    the one the harvester settles on) at ``frequency_hz`` (Hz); ``config`` is a dict from
    ``load_config`` or a path to a TOML file. Returns an ``orbits.PeriodicOrbit`` (times,
    states, multipliers, ``power`` in W); raises ValueError when no orbit is found."""
    from ..run.config import load_config
    from .diagram import find_start
    if not isinstance(config, dict):
        config = load_config(config)
    return find_start(config, frequency_hz, period, impacts)
