"""``python -m splinecas``: the command line (see :mod:`splinecas.cli`)."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
