"""The cross-dispersion window of a trace: fixed rows, or rows that follow a trace.

One normaliser per accepted form of the window:

* ``rows`` - a slice or integer indices: the same rows at every column;
* ``trace`` - the trace centre at every column: a number, a numpy array, a list, a
  masked array, a function of the column index, or a specreduce trace object
  (``FlatTrace``, ``FitTrace``, ``ArrayTrace``: anything with a ``trace`` array); the
  window is ``round(centre) ± half`` at each column.
"""

from __future__ import annotations

import numbers

import numpy as np

from .._utils.validation import positive_int
from ..exceptions import FrameError

__all__ = ["trace_centres", "window_rows"]


def trace_centres(trace, n_disp: int) -> np.ndarray:
    """The trace centre at each of ``n_disp`` columns, from any accepted form.

    Examples
    --------
    >>> from specutils_colorcal.extract.window import trace_centres
    >>> trace_centres([10, 10.5, 11], 3)
    array([10. , 10.5, 11. ])
    >>> trace_centres(lambda col: 10 + 0.5 * col, 3)
    array([10. , 10.5, 11. ])
    """
    if isinstance(trace, (np.ndarray, list, tuple)) or isinstance(trace, numbers.Real):
        values = trace
    elif hasattr(trace, "trace"):  # specreduce Trace objects
        values = trace.trace
    elif callable(trace):  # a function of the column index
        values = trace(np.arange(n_disp, dtype=float))
    else:
        raise TypeError(f"trace must be an array of centres (one per column), a function of "
                        f"the column, or a specreduce trace (FlatTrace, FitTrace, ArrayTrace), "
                        f"got {type(trace).__name__}")
    centre = np.ma.filled(np.ma.asarray(values, dtype=float), np.nan)
    if centre.ndim == 0:
        centre = np.full(n_disp, float(centre))
    if centre.shape != (n_disp,):
        raise FrameError(f"the trace has {centre.size} positions; the frame has {n_disp} "
                         "along the dispersion axis")
    if not np.all(np.isfinite(centre)):
        raise FrameError("the trace has NaN or masked positions; fit it first (FitTrace)")
    return centre


def window_rows(n_cross: int, n_disp: int, *, rows=None, trace=None, half: int | None = None):
    """(row index array of shape (h, n) or (h, 1), trace centre per column or None,
    description) of a window.

    Parameters
    ----------
    n_cross, n_disp : int
        Frame size across and along the dispersion.
    rows : slice or array of int, optional
        Fixed rows.
    trace : array-like or specreduce trace, optional
        Trace centre per column; the window holds ``half`` rows on each side.
    half : int
        Half-width of a trace window.
    """
    if rows is not None and trace is not None:
        raise TypeError("give rows= or trace=, not both")
    if trace is not None:
        centre = trace_centres(trace, n_disp)
        half = positive_int(half, "trace_width // 2", minimum=1)
        base = np.rint(centre).astype(int)
        idx = base[None, :] + np.arange(-half, half + 1)[:, None]
        if idx.min() < 0 or idx.max() >= n_cross:
            raise FrameError(f"the trace window (±{half} pixels around the trace) runs off the "
                             f"frame of {n_cross} rows; use a smaller trace_width")
        return idx, centre, f"trace ±{half}"
    if isinstance(rows, slice):
        idx = np.arange(n_cross)[rows]
    else:
        idx = np.asarray(rows)
        if idx.dtype.kind not in "iu":
            raise TypeError(f"rows must be a slice or integer indices, got {rows!r}")
        if idx.size and (idx.min() < 0 or idx.max() >= n_cross):
            raise FrameError(f"rows {rows!r} lie outside the frame's {n_cross} rows")
    if idx.size < 2:
        raise FrameError(f"the rows {rows!r} select {idx.size} cross-dispersion pixel(s) of "
                         f"{n_cross}; at least 2 (one of each colour row) are needed")
    return idx[:, None], None, f"rows {int(idx.min())}:{int(idx.max()) + 1}"
