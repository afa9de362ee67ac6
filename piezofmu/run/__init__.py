"""One co-simulation run: the config, its wiring to FMU parameters, the run, its outputs."""
