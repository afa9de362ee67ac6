"""piezofmu: impact-driven piezoelectric energy harvesters as FMI 2.0 co-simulations.

``piezofmu.physics`` holds the equations (shared by the FMUs, the orchestrator and the
analyses); ``build_fmu.py`` / ``piezofmu.fmu_build`` make the FMUs; ``piezofmu.cosim``
runs them on fmpy.
"""
__version__ = "0.1.0"
