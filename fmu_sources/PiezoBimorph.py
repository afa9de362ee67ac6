"""PiezoBimorph FMU: the piezoelectric bimorph with its resistive load (Eq. 3.17 / 4.11).

A thin wrapper: the equations live in ``piezofmu.physics``, which build_fmu.py bundles into
the FMU under a unique package name (it rewrites the ``piezofmu`` imports below).
"""
from piezofmu.fmi.beam_slave import BeamFmu as Fmi2Slave  # pythonfmu's loader looks for
from piezofmu.fmi.beam_slave import piezo_bimorph_from    # the text "class X(Fmi2Slave)"
from piezofmu.fmi.variables import PIEZO_BIMORPH


class PiezoBimorph(Fmi2Slave):
    description = "Piezoelectric bimorph (lumped or first mode) with a resistive load"
    VARIABLES = PIEZO_BIMORPH
    FACTORY = staticmethod(piezo_bimorph_from)

    # pythonfmu 0.7's library crashes on the second instantiation of a slave whose
    # __init__ is inherited from another module (seen here); defining it here avoids that.
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
