"""``python -m hoppercas`` runs the command-line interface."""

import sys

from hoppercas.cli import main

sys.exit(main())
