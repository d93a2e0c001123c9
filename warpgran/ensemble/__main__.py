"""``python -m warpgran.ensemble`` (``mpirun -n N python -m warpgran.ensemble``): the ensemble's
command, :func:`warpgran.ensemble.run.main`, with the F(d) figure that ``warpgran run`` draws
beside its result (:func:`warpgran.tools.cli.result_figure`; an entry point stands above every
layer, so it may hand the run layer a tool)."""

import sys

from ..tools.cli import result_figure
from .run import main

if __name__ == "__main__":
    sys.exit(main(figure=result_figure))
