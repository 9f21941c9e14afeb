"""``python -m ap_sim`` runs the simulator node."""

import sys

from .node import main

sys.exit(main())
