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

from .base import (Accumulator, bed_series_every, bed_series_points, cycle_window, field_every, landscape_every,
                   sample_step)
from .bed import ORDER_REACH, BedEnergies, BondOrder
from .intruders import IntruderFrames
from .jumps import Jumps
from .landscape import PairLandscape
from .measurement import Measurement, enabled_accumulators
from .pair_forces import PairForces
from .profiles import Profiles

__all__ = ["Accumulator", "BedEnergies", "BondOrder", "IntruderFrames", "Jumps", "Measurement", "ORDER_REACH", "PairForces",
           "PairLandscape", "Profiles", "bed_series_every", "bed_series_points", "cycle_window",
           "enabled_accumulators", "field_every", "landscape_every", "sample_step"]
