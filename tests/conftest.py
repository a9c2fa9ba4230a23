import os
import sys

# problems/ is a top-level package of the repository (installed too); make the
# checkout importable when tests run from a clean clone.
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
