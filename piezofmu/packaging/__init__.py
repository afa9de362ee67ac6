"""Making the FMUs and packing them: the build, the FMU cache and the SSP export."""
