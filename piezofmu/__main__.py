"""``python -m piezofmu``: the same as the ``piezofmu`` command."""
import sys

from .cli import main

sys.exit(main())
