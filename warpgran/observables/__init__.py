"""On-device accumulators and the measurement protocol of a batch, one module per family.

``pair_forces``, ``bed`` (energies, hexatic order), ``landscape``, ``profiles``, ``jumps``, with
their common ``base`` (the accumulator and the sampling schedule) and ``measurement``.

An accumulator is an object with ``launch_step(sim)`` / ``launch_chunk(sim)`` (see
:meth:`warpgran.simulation.Simulation.run`), device arrays that it sums into (float64), and
``results()`` returning host arrays. Each result has a *reduction*:

* ``"stack"``: one row per realisation (leading axis R, in the batch's realisation order). The
  ensemble concatenates rows in realisation order, so means and errors across realisations do
  not depend on how realisations were spread over ranks and batches.
* ``"sum"``: int64 counts (histograms), summed over realisations in any order.

Accumulators gate themselves on the device clock: nothing is summed during the transient
(``step < transient_cycles * steps_per_cycle``).

:class:`Measurement` runs the protocol: build the batch, relax, run ``run.transient_cycles``, then
``run.cycles`` measured cycles, with checkpointable state.
"""

from ..schema import (BED_COLUMNS, JUMP_COLUMNS, MSD_COLUMNS, PAIR_BLOCK_COLUMNS, PAIR_COLUMNS,  # noqa: F401
                      PROFILE_COLUMNS, REDUCTIONS, jump_geometry, landscape_geometry, msd_lags, profile_geometry)
from .base import (Accumulator, bed_series_every, bed_series_points, cycle_window, field_every,  # noqa: F401
                   landscape_every, sample_step)
from .bed import ORDER_REACH, BedEnergies, BondOrder  # noqa: F401
from .jumps import Jumps  # noqa: F401
from .landscape import PairLandscape  # noqa: F401
from .measurement import Measurement, enabled_accumulators  # noqa: F401
from .pair_forces import PairForces  # noqa: F401
from .profiles import Profiles  # noqa: F401
