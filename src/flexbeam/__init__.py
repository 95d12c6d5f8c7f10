"""flexbeam: fast, vibration-free, constraint-safe point-to-point motion of flexible beams."""

from .config import Config, ConfigError, load_config, parse_config
from .model import BeamModes, StateSpaceModel, beam_modes, frequency_roots, state_space

__version__ = "0.1.0"

__all__ = [
    "Config", "ConfigError", "load_config", "parse_config",
    "BeamModes", "StateSpaceModel", "beam_modes", "frequency_roots", "state_space",
    "__version__",
]
