"""Co-simulation on fmpy: FMU instances by variable name, and the master algorithm."""
