"""The RV curve of a series of frames, with the calibration zero point per frame."""

from __future__ import annotations

import numpy as np

__all__ = ["plot_rv_series"]


def plot_rv_series(table, *, truth=None, figure=None):
    """Plot the RVs against time with error bars, and each frame's calibration zero point.

    Uses matplotlib's object API (no pyplot state).

    Parameters
    ----------
    table : `~astropy.table.Table`
        An RV table (`~specutils_colorcal.rv.measure_rv_files`); only ``ok`` rows are
        drawn.
    truth : callable, optional
        ``truth(time) -> velocity in m/s`` drawn as a line (simulations).
    figure : `~matplotlib.figure.Figure`, optional
        Draw into this figure (default a new one).

    Returns
    -------
    `~matplotlib.figure.Figure`
        Top: the RV (total error bars, the lines' part as caps-free inner bars);
        bottom: the zero point of each frame's solution against the reference,
        weighted by the lines' velocity information, with its error - what
        self-calibration corrected for this star.

    Examples
    --------
    >>> from astropy.table import Table
    >>> from specutils_colorcal.rv import plot_rv_series
    >>> t = Table({"status": ["ok", "ok"], "time": [2460000.5, 2460001.5],
    ...            "rv": [10.0, -5.0], "rv_err": [3.0, 3.0], "rv_err_lines": [1.0, 1.0],
    ...            "rv_err_calibration": [2.8, 2.8], "zero_point_lines": [100.0, -400.0]})
    >>> len(plot_rv_series(t).axes)
    2
    """
    if figure is None:
        from .._utils.optional import figure_class

        Figure = figure_class("plot_rv_series")
        figure = Figure(figsize=(7.5, 5.5), layout="constrained")
    ok = np.array([str(s) == "ok" for s in table["status"]], dtype=bool)
    data = table[ok]
    values = {name: np.asarray(getattr(data[name], "value", data[name]), dtype=float)
              for name in ("time", "rv", "rv_err", "rv_err_lines", "rv_err_calibration",
                           "zero_point_lines")}
    system = table.meta.get("time_system", "BJD_TDB")
    t0 = np.floor(values["time"].min()) if ok.any() else 0.0
    t = values["time"] - t0
    top, bottom = figure.subplots(2, 1, sharex=True, height_ratios=(2, 1))
    top.errorbar(t, values["rv"] / 1e3, yerr=values["rv_err"] / 1e3, fmt="o", ms=4,
                 capsize=2, label="self-calibrated (total error)")
    top.errorbar(t, values["rv"] / 1e3, yerr=values["rv_err_lines"] / 1e3, fmt="none",
                 elinewidth=3, alpha=0.5, color="C1", label="lines' photon noise")
    if truth is not None and ok.any():
        grid = np.linspace(values["time"].min(), values["time"].max(), 400)
        top.plot(grid - t0, np.asarray(truth(grid), dtype=float) / 1e3, "-", color="0.4",
                 label="truth")
    top.set_ylabel(f"RV ({table.meta.get('rv_frame', 'barycentric')}) [km/s]")
    top.legend(loc="best", fontsize="small")
    top.set_title(f"Self-calibrated radial velocities: {int(ok.sum())} of {len(table)} frames")
    bottom.errorbar(t, values["zero_point_lines"] / 1e3,
                    yerr=values["rv_err_calibration"] / 1e3, fmt="s", ms=3, capsize=2,
                    color="C2")
    bottom.set_ylabel("zero point vs reference\n(line-weighted) [km/s]")
    bottom.set_xlabel(f"{system} - {t0:.0f} [d]")
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
    return figure
