"""Element formulations: one link discretized in its floating frame."""

from .beam import LinkFE, discretize
from .reduction import clamped_free_modes, modal_reduction

__all__ = ["LinkFE", "clamped_free_modes", "discretize", "modal_reduction"]
