"""Reading only the rows of a large frame that the calibrator uses (CLI).

A whole frame as float64 is 4 x its 16-bit file; the extraction uses the trace's
window, its sidebands and the rows about them - the rows its own options reach
(`~specutils_colorcal.extract.ExtractionOptions.rows_read`, the one place that geometry
is written). `read_for_fit` reads only those rows of a FITS frame (dispersion along the
rows): for fixed ``rows`` directly, and when the
trace is to be found, after finding it (`~specutils_colorcal.extract.trace.
find_trace_in_rows`) from the frame read a few rows at a time. It returns what
`~specutils_colorcal.ColorFractionCalibrator.fit` then takes - the frame's rows, the
window and the trace in the rows read - and the solution is the one of the whole frame.
Anything else (a DSLR raw file, ``dispersion_axis=0``, a trace given, a frame whose
trace cannot be found or fills it) is read whole, as before.
"""

from __future__ import annotations

import os

import numpy as np

from .._utils.warn import collect_warnings
from .calibration import read_reduced_frame
from ..detector import frame_noise_model
from ..exceptions import FrameError
from ..extract.trace import TraceFit, find_trace_in_rows
from .io import fits_frame_shape

__all__ = ["read_for_fit"]


def _row_reader(path, calibrator, pattern, calibration, n_columns):
    """``read(start, stop)``: the frame's rows, reduced, NaN where unusable (as the
    extraction's trace search sees them); ``read.range`` the usable values' min and max."""
    state = {"saturation": False, "range": [np.inf, -np.inf]}

    def read(start, stop):
        with collect_warnings():  # dropped: the rows used are read again, with warnings
            try:
                ccd = read_reduced_frame(path, pattern=pattern, rows=slice(start, stop),
                                         **calibration)
            except FrameError as exc:
                if "every pixel is NaN" not in str(exc):
                    raise
                return np.full((stop - start, n_columns), np.nan)
            if state["saturation"] is False:
                state["saturation"] = frame_noise_model(ccd, calibrator.detector)[2]
        data = np.asarray(ccd.data, dtype=float)
        bad = ~np.isfinite(data)
        if ccd.mask is not None:
            bad |= np.asarray(ccd.mask, bool)
        if state["saturation"] is not None:
            bad |= data >= state["saturation"]
        good = ~bad
        low = float(np.min(data, where=good, initial=np.inf))
        high = float(np.max(data, where=good, initial=-np.inf))
        state["range"][0] = min(state["range"][0], low)
        state["range"][1] = max(state["range"][1], high)
        data[bad] = np.nan
        return data

    read.range = state["range"]
    return read


def read_for_fit(path: str | os.PathLike, calibrator, *, pattern: str | None = None,
                 rows=None, trace=None, dispersion_axis: int | None = None, **calibration):
    """(frame, rows, trace) to give `~specutils_colorcal.ColorFractionCalibrator.fit`
    for the frame at ``path``: only the rows it uses read, when that can be done.

    Parameters
    ----------
    path : str or os.PathLike
        The raw frame.
    calibrator : `~specutils_colorcal.ColorFractionCalibrator`
        Its detector (the saturation level) and extraction options (the window, the
        sidebands and the rows they reach: `~specutils_colorcal.extract.ExtractionOptions.
        rows_read`) are used.
    pattern : str, optional
        A pattern replacing the frame's ``BAYERPAT``, as for
        `~specutils_colorcal.frames.calibration.read_reduced_frame`.
    rows, trace, dispersion_axis : optional
        The window, replacing the calibrator's extraction options' (``rows`` of the whole
        frame; a trace given has the whole frame read); default theirs.
    **calibration
        ``bias``, ``dark``, ``flat``, ``mask``, ``linearity_limit`` (read for the same rows).

    Returns
    -------
    tuple
        The frame (`~astropy.nddata.CCDData`, ``meta["CROPY0"]`` its first row when
        only some rows were read), the rows and the trace to fit it with (in its rows;
        a `~specutils_colorcal.extract.trace.TraceFit` for a trace found).
    """
    options = calibrator.extraction_options.with_window(rows=rows, trace=trace,
                                                        dispersion_axis=dispersion_axis)
    rows, trace = options.rows, options.trace

    def whole():
        return read_reduced_frame(path, pattern=pattern, **calibration), rows, trace

    if options.dispersion_axis != 1 or trace is not None \
            or calibration.get("flat") is not None \
            or (rows is not None and not isinstance(rows, slice)):
        return whole()  # a flat is normalised over the rows read: read it whole
    try:
        shape = fits_frame_shape(path)
    except (FrameError, OSError, TypeError, ValueError):
        return whole()  # its own error, as before
    if shape is None or len(shape) != 2 or shape[0] < 16:
        return whole()
    n_rows, n_columns = shape
    if rows is not None:
        chosen = range(n_rows)[rows]
        if chosen.step != 1 or len(chosen) < 2:
            return whole()  # the extraction refuses it
        start, stop = options.rows_read(chosen.start, chosen.stop - 1, n_rows, sigma=None,
                                        half=(len(chosen) - 1) // 2)
        frame = read_reduced_frame(path, pattern=pattern, rows=slice(start, stop),
                                   **calibration)
        return frame, slice(chosen.start - start, chosen.stop - start), None
    read = _row_reader(path, calibrator, pattern, calibration, n_columns)
    try:
        found = find_trace_in_rows(read, shape)
    except FrameError:
        return whole()  # the extraction warns and uses every row
    low, high = read.range
    if not np.isfinite(low) or high == low:
        return whole()
    half = options.found_trace_half(found.sigma)
    lo = int(np.rint(found.centre).min()) - half
    hi = int(np.rint(found.centre).max()) + half
    if lo < 0 or hi >= n_rows:
        return whole()  # the trace fills the frame: every row is used
    start, stop = options.rows_read(lo, hi, n_rows, sigma=found.sigma, half=half)
    frame = read_reduced_frame(path, pattern=pattern, rows=slice(start, stop), **calibration)
    return frame, None, TraceFit(centre=found.centre - start, sigma=found.sigma)
