import os
import sys

# problems/ is a top-level package of the repository (installed too); make the
# checkout importable when tests run from a clean clone.
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
# The tests are grouped by layer (model, methods, ladder, tasks, interfaces, system); what they share
# (the hand-derived oracle, data/) stays here, importable from every group.
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
