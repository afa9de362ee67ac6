"""PiezoBimorph FMU: the piezoelectric bimorph with its resistive load (Eq. 3.17 / 4.11).

A thin wrapper: the equations live in ``piezofmu.physics``, which build_fmu.py bundles into
the FMU under a unique package name (it rewrites the ``piezofmu`` imports below).
"""
from piezofmu.fmi.beam_slave import BeamFmu, piezo_bimorph_from
from piezofmu.fmi.variables import PIEZO_BIMORPH


class PiezoBimorph(BeamFmu):
    description = "Piezoelectric bimorph (lumped or first mode) with a resistive load"
    VARIABLES = PIEZO_BIMORPH
    FACTORY = staticmethod(piezo_bimorph_from)
