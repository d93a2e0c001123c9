"""The measurement: what is recorded of a run, how it is reduced, and what it means.

``schema`` describes every result (its name, reduction and columns with their units),
``units`` the unit of every config field and result column, ``statistics`` the mean and error
over realisations, ``observables`` the on-device accumulators (Warp; one module per family) and
``analysis`` the numbers and fits drawn from results (NumPy and SciPy only: it never imports
Warp, and neither do ``schema``, ``units`` and ``statistics``). It imports :mod:`warpgran.config`
and, for the accumulators only, :mod:`warpgran.engine`; never MPI, plotting or the layers above.
"""
