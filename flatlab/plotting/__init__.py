"""Figure helpers: the boilerplate of flatlab's standard plots, kept out of notebooks.

Every function takes data or a result object, draws on new or given axes and
returns the figure, with labelled axes in SI units.
"""

from .core import (
    plot_flat_outputs,
    plot_formation_errors,
    plot_paths,
    plot_tracking_errors,
    save_figure,
    style,
)

__all__ = [
    "plot_flat_outputs",
    "plot_formation_errors",
    "plot_paths",
    "plot_tracking_errors",
    "save_figure",
    "style",
]
