"""``python -m forceqp``: the command line (see :mod:`forceqp.cli`)."""

import sys

from .cli import main

sys.exit(main())
