"""Analysis: metrics and figures."""

from .figures import plot_mode_shapes

__all__ = ["plot_mode_shapes"]
