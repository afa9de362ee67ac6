"""DrivingBeam FMU: the soft driving beam under base motion (docs/design.md, Eq. 3.9 / 4.9).

A thin wrapper: the equations live in ``piezofmu.physics``, which build_fmu.py bundles into
the FMU under a unique package name (it rewrites the ``piezofmu`` imports below).
"""
from piezofmu.fmi.beam_slave import BeamFmu as Fmi2Slave  # pythonfmu's loader looks for
from piezofmu.fmi.beam_slave import driving_beam_from     # the text "class X(Fmi2Slave)"
from piezofmu.fmi.variables import DRIVING_BEAM


class DrivingBeam(Fmi2Slave):
    description = "Soft driving beam (lumped or first Euler-Bernoulli mode) under base motion"
    VARIABLES = DRIVING_BEAM
    FACTORY = staticmethod(driving_beam_from)

    # pythonfmu 0.7's library crashes on the second instantiation of a slave whose
    # __init__ is inherited from another module (seen here); defining it here avoids that.
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
