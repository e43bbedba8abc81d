"""Drift monitoring: a batch's zero point and dispersion against time."""

from __future__ import annotations

import math
import os

import astropy.units as u
import numpy as np
from astropy.table import QTable, Table
from astropy.time import Time

from ..solution import ColorWavelengthSolution
from .summary import RELATIVE_COLUMNS, parse_utc, read_summary, relative_row

__all__ = ["drift_series", "plot_drift"]


def drift_series(summary, *, reference_solution=None):
    """Zero point and dispersion of the ``ok`` frames of a batch against time.

    Parameters
    ----------
    summary : `~astropy.table.Table`, str or path-like
        A summary from `calibrate_files`, or its file (or directory).
    reference_solution : str, path-like or `~specutils_colorcal.ColorWavelengthSolution`, optional
        The epoch the changes are taken from. Default: the batch's own reference
        solution when its summary has the ``relative_*`` columns, else the first frame.
        The changes come from the frames' solution files
        (`~specutils_colorcal.ColorWavelengthSolution.relative_to`): the sensor error
        common to both epochs is removed from their errors.

    Returns
    -------
    `~astropy.table.QTable`
        Sorted by time, one row per ``ok`` frame with a ``DATE-OBS``: ``time``
        (`~astropy.time.Time`), ``hours`` since the first frame, ``file``,
        ``zero_point`` and ``zero_point_err`` (m/s), ``dispersion_change_ppm`` and
        ``dispersion_change_ppm_err`` (parts per million of the reference's mean
        dispersion; NaN when the summary lacks them); the changes from the reference
        epoch ``relative_zero_point``, ``relative_zero_point_err`` (statistical),
        ``relative_zero_point_accuracy`` (total, NaN when unknown) in m/s and
        ``relative_dispersion_ppm``, ``relative_dispersion_ppm_err`` (NaN where a
        solution file is missing). ``meta["relative_to"]`` says which epoch; ``meta``
        holds the weighted linear drift rate of the zero point, ``zero_point_slope``
        and ``zero_point_slope_err`` (m/s per hour), and ``n_skipped`` (frames failed
        or without ``DATE-OBS``).

    Raises
    ------
    ValueError
        No ``ok`` frame with a ``DATE-OBS``.

    Examples
    --------
    >>> from astropy.table import Table
    >>> from specutils_colorcal.batch import drift_series
    >>> t = Table({"file": ["a.fits", "b.fits", "c.fits"], "status": ["ok"] * 3,
    ...            "date_obs": ["2026-01-01T00:00:00", "2026-01-01T02:00:00",
    ...                         "2026-01-01T01:00:00"],
    ...            "zero_point": [0.0, 20.0, 10.0], "rv_precision": [1.0, 1.0, 1.0]})
    >>> d = drift_series(t)
    >>> d["hours"].value.round(6).tolist(), round(d.meta["zero_point_slope"], 6)
    ([0.0, 1.0, 2.0], 10.0)
    """
    table = summary if isinstance(summary, Table) else read_summary(summary)
    status = np.array([str(s) for s in table["status"]])
    dates = np.array([str(s).strip() for s in table["date_obs"]])
    use = (status == "ok") & (dates != "") & (dates != "--")
    if not use.any():
        raise ValueError("no calibrated frame with a DATE-OBS in the summary; drift "
                         "needs the time of each observation")
    sub = table[use]
    parsed = []
    for name, text in zip(sub["file"], dates[use]):
        try:
            parsed.append(parse_utc(text))
        except ValueError as exc:
            raise ValueError(f"the date_obs of {name} in the summary: {exc}; fix the "
                             "frame's DATE-OBS and calibrate it again") from None
    times = Time(parsed)
    order = np.argsort(times.jd)
    sub, times = sub[order], times[order]

    def values(name):
        if name not in sub.colnames:
            return np.full(len(sub), np.nan)
        return np.asarray(getattr(sub[name], "value", sub[name]), dtype=float)

    out = QTable()
    out["time"] = times
    out["hours"] = (times - times[0]).to_value(u.h) * u.h
    out["file"] = [str(f) for f in sub["file"]]
    out["zero_point"] = values("zero_point") * (u.m / u.s)
    out["zero_point_err"] = values("rv_precision") * (u.m / u.s)
    disp, disp_err = values("dispersion"), values("dispersion_err")
    with np.errstate(invalid="ignore", divide="ignore"):
        out["dispersion_change_ppm"] = values("dispersion_change_ppm")
        out["dispersion_change_ppm_err"] = 1e6 * disp_err / np.abs(disp)
    rel, out.meta["relative_to"] = _relative(sub, values, reference_solution)
    for name in RELATIVE_COLUMNS:
        unit = None if name.startswith("relative_dispersion") else u.m / u.s
        out[name] = rel[name] if unit is None else rel[name] * unit
    slope, slope_err = _weighted_slope(out["hours"].value, out["zero_point"].value,
                                       out["zero_point_err"].value)
    out.meta["zero_point_slope"] = slope
    out.meta["zero_point_slope_err"] = slope_err
    out.meta["slope_unit"] = "m / s / h"
    out.meta["n_skipped"] = int((~use).sum())
    return out


def _relative(sub, values, reference):
    """The relative columns of the rows ``sub`` and what they are relative to."""
    have = {name: values(name) for name in RELATIVE_COLUMNS}
    if reference is None and np.any(np.isfinite(have["relative_zero_point"])):
        return have, "the batch's reference solution"
    paths = [str(p) for p in sub["solution"]] if "solution" in sub.colnames else []
    out = {name: np.full(len(sub), np.nan) for name in RELATIVE_COLUMNS}
    if reference is None:
        if not paths or not os.path.isfile(paths[0]):
            return out, "none (no solution files)"
        reference, label = ColorWavelengthSolution.read(paths[0]), f"first frame ({paths[0]})"
    elif isinstance(reference, ColorWavelengthSolution):
        label = "the given reference solution"
    else:
        label = os.fspath(reference)
        reference = ColorWavelengthSolution.read(reference)
    for i, path in enumerate(paths):
        if os.path.isfile(path):
            row = relative_row(ColorWavelengthSolution.read(path), reference)
            for name in RELATIVE_COLUMNS:
                out[name][i] = row[name]
    return out, label


def _weighted_slope(t, y, err) -> tuple[float, float]:
    good = np.isfinite(t) & np.isfinite(y) & np.isfinite(err) & (err > 0)
    if good.sum() < 2 or np.ptp(t[good]) == 0:
        return math.nan, math.nan
    w = 1.0 / err[good] ** 2
    a = np.vstack([np.ones(good.sum()), t[good]]).T
    cov = np.linalg.inv(a.T @ (a * w[:, None]))
    beta = cov @ (a.T @ (w * y[good]))
    return float(beta[1]), float(np.sqrt(cov[1, 1]))


def plot_drift(summary, ax=None):
    """Plot the zero point and the dispersion change against time, with error bars.

    Uses matplotlib's object API (no pyplot state), so it is safe in scripts,
    servers and notebooks alike.

    Parameters
    ----------
    summary : `~astropy.table.Table`, str or path-like
        A batch summary (see `drift_series`), or the table `drift_series` returned.
    ax : `~matplotlib.axes.Axes` or pair of Axes, optional
        Where to draw: one Axes gets the zero point only; a pair gets the zero point
        and the dispersion change. Default a new figure with two panels.

    Returns
    -------
    `~matplotlib.figure.Figure`

    Examples
    --------
    >>> from astropy.table import Table
    >>> from specutils_colorcal.batch import plot_drift
    >>> t = Table({"file": ["a", "b"], "status": ["ok", "ok"],
    ...            "date_obs": ["2026-01-01T00:00:00", "2026-01-01T01:00:00"],
    ...            "zero_point": [0.0, 5.0], "rv_precision": [1.0, 1.0]})
    >>> fig = plot_drift(t)
    >>> len(fig.axes)
    2
    """
    data = summary if (isinstance(summary, Table) and "hours" in summary.colnames) \
        else drift_series(summary)
    if ax is None:
        from .._utils.optional import figure_class

        Figure = figure_class("plot_drift")
        fig = Figure(figsize=(7.5, 5.5), layout="constrained")
        axes = list(fig.subplots(2, 1, sharex=True))
    else:
        axes = list(ax) if isinstance(ax, (list, tuple, np.ndarray)) else [ax]
        fig = axes[0].figure
    t = data["hours"].value
    zp, zp_err = data["zero_point"].value, data["zero_point_err"].value
    axes[0].errorbar(t, zp, yerr=zp_err, fmt="o", ms=3, capsize=2, label="frames")
    slope = data.meta.get("zero_point_slope", math.nan)
    if np.isfinite(slope):
        w = 1.0 / zp_err**2
        intercept = np.sum(w * (zp - slope * t)) / np.sum(w)
        axes[0].plot(t, intercept + slope * t, "-", color="C1",
                     label=f"linear drift {slope:.3g} ± "
                           f"{data.meta.get('zero_point_slope_err', math.nan):.2g} m/s/h")
        axes[0].legend(loc="best", fontsize="small")
    axes[0].set_ylabel("zero point vs reference [m/s]")
    axes[0].set_title(f"Drift from colour: {len(data)} frames from "
                      f"{data['time'][0].isot[:19]}")
    if len(axes) > 1:
        dc = np.asarray(data["dispersion_change_ppm"], dtype=float)
        dc_err = np.asarray(data["dispersion_change_ppm_err"], dtype=float)
        axes[1].errorbar(t, dc, yerr=dc_err, fmt="s", ms=3, capsize=2, color="C2")
        axes[1].set_ylabel("dispersion change [ppm]")
    axes[-1].set_xlabel("hours since first frame")
    for a in axes:
        a.grid(True, alpha=0.3)
    return fig
