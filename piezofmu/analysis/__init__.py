"""Periodic impact motions of the harvester: the coupled exact flow, periodic orbits by
Newton on the impact map, their stability (saltation matrices), admissibility,
pseudo-arclength continuation in frequency with bifurcation detection, and average power.

Modules: ``system`` (combined linear flow and reset), ``trajectory`` (event-driven exact
simulation), ``orbits``, ``stability``, ``admissibility``, ``continuation``, ``power``.
"""
