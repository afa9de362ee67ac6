#!/usr/bin/env python3
"""Build the five FMUs: ``python build_fmu.py [--out DIR]`` (default build/fmus).

DrivingBeam, PiezoBimorph, ImpactController, ContactForce and BaseExcitation. Each FMU is
a pythonfmu build of a script in ``fmu_sources/``, finished here so that it is valid and
self-contained (the reasons are in ``piezofmu/packaging/build.py``).
"""
import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from piezofmu.packaging.build import DEFAULT_OUT, build_all, refresh_prebuilt_shim  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help=f"output folder (default {DEFAULT_OUT})")
    parser.add_argument("--refresh-shim", action="store_true",
                        help="first compile fmu_sources/shim/linux64/status_shim.so from "
                             "status_shim.c (needs a C compiler)")
    args = parser.parse_args(argv)
    if args.refresh_shim:
        print(refresh_prebuilt_shim())
    for path in build_all(args.out):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
