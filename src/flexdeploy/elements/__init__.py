"""Element formulations: one link discretized in its floating frame."""

from .beam import LinkFE, discretize

__all__ = ["LinkFE", "discretize"]
