"""``python -m warpgran`` (and the ``warpgran`` script) run the ensemble command.

The same as ``python -m warpgran.ensemble``; see that module for the options.
"""

import sys

from .ensemble import main

if __name__ == "__main__":
    sys.exit(main())
