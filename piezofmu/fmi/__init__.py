"""The FMI side of piezofmu: the variables of each FMU and the slave core that the
scripts in ``fmu_sources/`` wrap. Bundled into every FMU together with ``physics``."""

# Every submodule at once: in a Python host the FMUs share one bundled package in
# sys.modules, imported from the first FMU's extraction folder, which a host such as
# fmpy.simulate_fmu deletes after its run; a submodule imported later from there fails.
from . import beam_slave, derivatives, feedthrough, slave_support, variables  # noqa: F401,E402
