"""piezofmu: impact-driven piezoelectric energy harvesters as FMI 2.0 co-simulations.

The public API::

    import piezofmu
    result = piezofmu.simulate("examples/model1_bounce.toml", out_dir="out/model1")
    orbit = piezofmu.periodic_orbit("examples/model1_bounce.toml", frequency_hz=7.96)
    branches = piezofmu.bifurcation_diagram(piezofmu.load_config(path), 7.0, 9.0)

The rooms (docs/design.md has the equations and conventions): ``physics`` (the equations,
once, shared by the FMUs, the master and the analyses), ``fmi`` (the FMU interfaces and slave
behaviour, bundled into every FMU), ``packaging`` (build, cache, SSP export), ``cosim`` (the
master on fmpy), ``run`` (config, wiring, one simulation and its outputs), ``analysis``
(periodic orbits, stability, continuation), ``studies`` (demo, directly excited bimorph,
sweeps) and ``cli``.
"""
__version__ = "0.1.0"
import os as _os

# One BLAS thread: the matrices here are 6x6, and with OpenBLAS worker threads alive a
# process that has run pythonfmu FMUs crashes at exit now and then (heap corruption seen in
# OpenBLAS's thread shutdown, about 1 run in 7 here; never with one thread). Must be set
# before numpy is first imported.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from .analysis import periodic_orbit  # noqa: E402
from .analysis.continuation import continue_orbit  # noqa: E402
from .analysis.diagram import bifurcation_diagram  # noqa: E402
from .packaging.cache import build_fmus  # noqa: E402
from .run.config import ConfigError, load_config  # noqa: E402
from .run.result import open_result  # noqa: E402
from .run.simulation import Result, simulate  # noqa: E402

__all__ = ["simulate", "Result", "open_result", "load_config", "ConfigError", "build_fmus",
           "periodic_orbit", "continue_orbit", "bifurcation_diagram", "__version__"]
