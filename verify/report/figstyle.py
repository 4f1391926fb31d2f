"""How the report's figures are drawn so that they are legible where report.html shows them.

A module of its own (not :mod:`verify.report.document`) because every stage that draws
a figure imports it, and a stage re-runs when a module it imports changes: the
report's page layout can then change without recomputing the stages.

report.html shows a figure at most :data:`TEXT_WIDTH_PX` wide; figures are
saved at 110 dpi (:func:`verify.common.io.figure_png`). A full-width figure is
:data:`FIGURE_WIDTH_IN` = 10 in = 1100 px, shown at 928 px (0.84 of its
size), so a 9.5 pt font, 14.5 px in the file, is 12.2 px on screen (issue 21 asks 12 px).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

from verify.common.io import FIGURE_DPI  # the resolution the fonts below are chosen for

__all__ = ["TEXT_WIDTH_PX", "FIGURE_WIDTH_IN", "FIGURE_DPI", "FIGURE_RC", "MIN_FONT_PT", "legible"]

#: Width of the text column of report.html [CSS px]; figures are shown at most this wide.
TEXT_WIDTH_PX = 928
#: Width of a full-width figure [in].
FIGURE_WIDTH_IN = 10.0
#: Smallest font a report figure uses [pt].
MIN_FONT_PT = 9.5
#: Matplotlib settings of every report figure (:func:`legible`): no text below :data:`MIN_FONT_PT`.
FIGURE_RC = {
    "font.size": 10.5, "axes.titlesize": 10.5, "axes.labelsize": 10.5, "xtick.labelsize": 9.5,
    "ytick.labelsize": 9.5, "legend.fontsize": MIN_FONT_PT, "legend.title_fontsize": MIN_FONT_PT,
    "figure.titlesize": 11.5, "legend.framealpha": 0.85, "axes.grid": True, "grid.alpha": 0.3,
    "lines.linewidth": 1.3, "axes.formatter.use_mathtext": True,
}


def legible(fn: Callable) -> Callable:
    """Decorator for a figure function: draw it under :data:`FIGURE_RC`."""
    import matplotlib

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with matplotlib.rc_context(FIGURE_RC):
            return fn(*args, **kwargs)

    return wrapper
