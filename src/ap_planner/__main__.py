"""``python -m ap_planner`` runs the planner node."""

import sys

from .node import main

sys.exit(main())
