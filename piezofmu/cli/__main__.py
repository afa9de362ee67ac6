"""``python -m piezofmu.cli``: the same as the ``piezofmu`` command."""
import sys

from . import main

sys.exit(main())
