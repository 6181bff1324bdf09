"""The attended voice: spatial filters steered by a direction, and their scores (layer 4, fusion)."""

from .core import METHODS, EnhanceConfig, Enhancer, azimuth_function, enhance, resolve_head

__all__ = ["METHODS", "EnhanceConfig", "Enhancer", "azimuth_function", "enhance", "resolve_head"]
