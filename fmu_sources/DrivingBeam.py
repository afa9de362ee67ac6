"""DrivingBeam FMU: the soft driving beam under base motion (docs/design.md, Eq. 3.9 / 4.9).

A thin wrapper: the equations live in ``piezofmu.physics``, which build_fmu.py bundles into
the FMU under a unique package name (it rewrites the ``piezofmu`` imports below).
"""
from piezofmu.fmi.beam_slave import BeamFmu, driving_beam_from
from piezofmu.fmi.variables import DRIVING_BEAM


class DrivingBeam(BeamFmu):
    description = "Soft driving beam (lumped or first Euler-Bernoulli mode) under base motion"
    VARIABLES = DRIVING_BEAM
    FACTORY = staticmethod(driving_beam_from)
