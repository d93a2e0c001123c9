"""The ground floor: the frozen, validated configuration that every layer reads.

``sections`` holds one frozen dataclass per TOML table (each field's unit, range and meaning),
``loading`` the whole :class:`Config` and :func:`load_config` (TOML or a dict -> checked, frozen),
``toml`` the TOML text in and out, ``limits`` the numerical bounds the checks use. This layer
imports nothing else of warpgran, and never Warp, MPI or plotting.

Use::

    from warpgran.config import load_config
    cfg = load_config("configs/default.toml", overrides=["drive.A0=0.75", "run.realisations=8"])
"""

from .loading import Config, load_config
from .sections import OMEGA, SAMPLE_KEYS, SECTIONS, SLOT_KEYS, ConfigError, field_info, field_keys
from .toml import read_toml

__all__ = ["Config", "ConfigError", "OMEGA", "SAMPLE_KEYS", "SECTIONS", "SLOT_KEYS", "field_info", "field_keys",
           "load_config", "read_toml"]
