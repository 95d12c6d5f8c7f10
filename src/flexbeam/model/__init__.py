"""The physical model: beam modes (section II) and the state space (8)-(10)."""

from .beam import BeamModes, beam_modes, frequency_function, frequency_roots
from .plant import OUTPUT_NAMES, StateSpaceModel, state_space

__all__ = ["BeamModes", "beam_modes", "frequency_function", "frequency_roots",
           "OUTPUT_NAMES", "StateSpaceModel", "state_space"]
