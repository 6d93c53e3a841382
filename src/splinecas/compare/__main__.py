"""``python -m splinecas.compare``: the ``compare`` subcommand on its own."""

import sys

from .cli import main

sys.exit(main())
