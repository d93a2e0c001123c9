"""The tools: the ``warpgran`` command and what it drives besides a run.

``cli`` (one command, its subcommands and ``info``), ``plot`` and ``figures`` (every figure a
result supports), ``snapshot`` (a realisation drawn to PNG or a movie), ``bench`` (throughput),
``pareto`` (run time against error) and ``stability`` (the stability map). The top floor: it may
import every layer below, and nothing imports it.
"""
