"""``python -m hoppercas.cli`` runs the command line (as ``python -m hoppercas`` does)."""

import sys

from hoppercas.cli import main

sys.exit(main())
