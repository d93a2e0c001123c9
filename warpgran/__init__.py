"""warpgran: a horizontally shaken granular monolayer with intruders, on GPUs with NVIDIA Warp.

The model is Codina & Pagonabarraga, "Asymmetric and Long Range Interactions in Shaken Granular
Media", made precise in docs/model.md. Units: mean grain diameter 1, grain mass 1, tray period 1.
"""

from .config import Config, ConfigError, load_config
from .simulation import Simulation, SimulationError

__version__ = "0.1.0"
__all__ = ["Config", "ConfigError", "load_config", "Simulation", "SimulationError", "__version__"]
