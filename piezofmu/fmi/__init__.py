"""The FMI side of piezofmu: the variables of each FMU and the slave core that the
scripts in ``fmu_sources/`` wrap. Bundled into every FMU together with ``physics``."""
