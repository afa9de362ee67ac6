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

#: The public names and the modules that define them, imported on first use (PEP 562): a
#: sweep worker or an FMU host that needs one run imports neither the analyses nor h5py.
_API = {"simulate": ".run.simulation", "Result": ".run.simulation",
        "open_result": ".run.result", "load_config": ".run.config",
        "ConfigError": ".run.config", "build_fmus": ".packaging.cache",
        "periodic_orbit": ".analysis", "continue_orbit": ".analysis.continuation",
        "bifurcation_diagram": ".analysis.diagram"}
__all__ = [*_API, "__version__"]


def __getattr__(name):
    if name not in _API:
        raise AttributeError(f"module 'piezofmu' has no attribute {name!r}")
    import importlib
    value = getattr(importlib.import_module(_API[name], __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted([*globals(), *_API])
