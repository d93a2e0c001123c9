"""The engine: what one step of many realisations computes, on a Warp device.

``space`` (periodic box), ``contact`` (the force law of one contact and the neighbour loop),
``noise`` (counter-based Gaussian noise), ``integrate`` (the exponential OU step and the step
kernel), ``neighbors`` (the Verlet list over ``wp.HashGrid``), ``scene`` (initial grains and
intruders), ``relaxation`` (overlap removal before the dynamics), ``onchip`` (the on-chip step
path), ``simulation`` (:class:`~warpgran.engine.simulation.Simulation`: state and the step order),
``faults`` (what stops a run), ``options`` (how a batch runs, never what it computes) and
``reference`` (a NumPy reference step for the tests). It imports only :mod:`warpgran.config`,
never MPI, plotting or the layers above (measure, ensemble, tools).
"""
