"""``python -m warpgran.ensemble`` (``mpirun -n N python -m warpgran.ensemble``): the ensemble's
command, :func:`warpgran.ensemble.run.main`."""

import sys

from .run import main

if __name__ == "__main__":
    sys.exit(main())
