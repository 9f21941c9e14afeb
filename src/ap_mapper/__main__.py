"""`python -m ap_mapper` runs the mapper node."""

import sys

from ap_mapper.node import main

if __name__ == "__main__":
    sys.exit(main())
