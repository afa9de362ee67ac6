"""piezofmu: impact-driven piezoelectric energy harvesters as FMI 2.0 co-simulations.

``piezofmu.physics`` holds the equations (shared by the FMUs, the orchestrator and the
analyses); ``build_fmu.py`` / ``piezofmu.fmu_build`` make the FMUs; ``piezofmu.cosim``
runs them on fmpy.
"""
__version__ = "0.1.0"
import os as _os

# One BLAS thread: the matrices here are 6x6, and with OpenBLAS worker threads alive a
# process that has run pythonfmu FMUs crashes at exit now and then (heap corruption seen in
# OpenBLAS's thread shutdown, about 1 run in 7 here; never with one thread). Must be set
# before numpy is first imported.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
