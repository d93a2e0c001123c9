"""``python -m warpgran`` (and the ``warpgran`` script): the one command, :mod:`warpgran.cli`.

``warpgran run | plot | snapshot | bench | pareto | stability | info``; ``python -m
warpgran.ensemble`` still runs the ensemble directly.
"""

import sys

from .tools.cli import main

if __name__ == "__main__":
    sys.exit(main())
