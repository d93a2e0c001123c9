"""warpgran: a horizontally shaken granular monolayer with intruders, on GPUs with NVIDIA Warp.

The model is Codina & Pagonabarraga, "Asymmetric and Long Range Interactions in Shaken Granular
Media", made precise in docs/model.md. Units: mean grain diameter 1, grain mass 1, tray period 1.

``Simulation`` and ``SimulationError`` load Warp on first use, so reading and analysing results
(:mod:`warpgran.ensemble.io`, :mod:`warpgran.measure.analysis`, :mod:`warpgran.measure.schema`)
works without it. The layers, from the ground up: :mod:`warpgran.config`, :mod:`warpgran.engine`,
:mod:`warpgran.measure`, :mod:`warpgran.ensemble` (the run), :mod:`warpgran.tools`
(docs/architecture.md).
"""

from .config.loading import Config, load_config
from .config.sections import ConfigError

__version__ = "0.1.0"
__all__ = ["Config", "ConfigError", "load_config", "Simulation", "SimulationError", "__version__"]


def __getattr__(name):
    if name in ("Simulation", "SimulationError"):
        from .engine import faults, simulation

        return simulation.Simulation if name == "Simulation" else faults.SimulationError
    raise AttributeError(f"module 'warpgran' has no attribute {name!r}")
