"""Optional dependencies: matplotlib, for the figures only (the ``plot`` extra).

Every figure function gets matplotlib's `~matplotlib.figure.Figure` from `figure_class`,
which raises an `ImportError` naming the extra to install when matplotlib is missing;
everything else in the package works without it.
"""

from __future__ import annotations

__all__ = ["PLOT_INSTALL", "figure_class", "plotting_available"]

#: The command that installs what the figures need.
PLOT_INSTALL = 'pip install "specutils-colorcal[plot]"'


def figure_class(what: str) -> type:
    """matplotlib's `~matplotlib.figure.Figure`, or an `ImportError` saying that ``what``
    needs matplotlib and how to install it.

    Examples
    --------
    >>> from specutils_colorcal._utils.optional import figure_class
    >>> figure_class("the QA figure").__name__
    'Figure'
    """
    try:
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise ImportError(f"{what} needs matplotlib, which is not installed; install it "
                          f"with: {PLOT_INSTALL}") from exc
    return Figure


def plotting_available() -> bool:
    """Whether matplotlib can be imported (the figures can be drawn)."""
    try:
        figure_class("")
    except ImportError:
        return False
    return True
