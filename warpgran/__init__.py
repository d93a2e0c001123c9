"""warpgran: a horizontally shaken granular monolayer with intruders, on GPUs with NVIDIA Warp.

The model is Codina & Pagonabarraga, "Asymmetric and Long Range Interactions in Shaken Granular
Media", made precise in docs/model.md. Units: mean grain diameter 1, grain mass 1, tray period 1.

``Simulation`` and ``SimulationError`` load Warp on first use, so reading and analysing results
(:mod:`warpgran.io`, :mod:`warpgran.analysis`, :mod:`warpgran.schema`) works without it.
"""

from .config import Config, ConfigError, load_config

__version__ = "0.1.0"
__all__ = ["Config", "ConfigError", "load_config", "Simulation", "SimulationError", "__version__"]


def __getattr__(name):
    if name in ("Simulation", "SimulationError"):
        from . import simulation

        return getattr(simulation, name)
    raise AttributeError(f"module 'warpgran' has no attribute {name!r}")
