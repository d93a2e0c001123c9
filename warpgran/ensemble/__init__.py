"""The run: an ensemble of sweep points x realisations over MPI ranks into one HDF5 result.

``sweep`` expands a config's ``[sweep]`` table into points, ``preflight`` checks that each task
fits before any work, ``scheduler`` holds the communicator (MPI or a serial stand-in), tasks,
batches, their balance and combination, ``progress`` rank 0's display of every rank's progress,
``protocol`` a batch's run, checkpoints, resume and stop signals, ``run`` the command
(``python -m warpgran.ensemble``, ``warpgran run``), ``phases`` its phases one function each,
``context`` what they share (the frozen run context, the run's state, the test hooks),
``checkpoint`` the run directory, ``io`` the result file, ``output_files`` the output-path
policy, ``provenance`` versions and revision, ``trajectory`` GSD frames, ``arguments`` the
command-line conventions every warpgran command shares. It imports the layers below (config,
engine, measure), never the tools; only ``scheduler`` imports mpi4py, and reading a result
(``io``) needs no Warp.
"""
