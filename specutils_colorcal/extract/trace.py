"""Finding the trace of a raw Bayer frame, and the width and position of its profile.

The mosaic's rows alternate in colour (R/G, then G/B), so a cross-dispersion profile of
raw pixels is a saw-tooth; the sum of every 2x2 cell is colour-neutral. `find_trace`
starts from the peaks of that half-resolution image (`trace_start`: per bin of columns
the median profile's peak, a clipped quadratic through them), maps the start back to the
frame's own pixel coordinates and refines it twice on the full-resolution rows
(`refine_trace`); `profile_width` measures the profile's RMS width about any trace, and
`centroid_drift` how far the profile's centre moves across a fixed window (for the
warning that a fixed window does not follow a tilted trace).

The start is written here, with numpy, rather than taken from specreduce's
`~specreduce.tracing.FitTrace` (a Gaussian peak per bin, a quadratic through them), which
it replaced: importing specreduce imports specutils, ndcube and matplotlib (about 1.4 s,
more than the rest of a ``colorcal calibrate``), and the start is only where the two
refinements begin. The traces found agree with those from a FitTrace start within 0.04
pixel, and are no farther from the truth (``tests/test_extract_trace.py``). specreduce's
trace objects are still accepted wherever a trace is given (``trace=``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..exceptions import FrameError

__all__ = ["TraceFit", "find_trace", "find_trace_in_rows", "trace_start", "refine_trace",
           "profile_width", "centroid_drift"]


@dataclasses.dataclass(frozen=True)
class TraceFit:
    """A trace found in a frame: its centre at every column and its profile's width."""

    centre: np.ndarray
    sigma: float


def _cell_sums(data: np.ndarray) -> np.ndarray:
    """Sum of every 2x2 cell (NaN pixels count as missing: the cell mean times 4)."""
    ny, nx = (data.shape[0] // 2) * 2, (data.shape[1] // 2) * 2
    d = data[:ny, :nx]
    cells = np.ascontiguousarray(d).reshape(ny // 2, 2, nx // 2, 2)
    if not np.isnan(cells).any():  # the same sums as nanmean's, without its copies
        return cells.sum(axis=(1, 3))
    # nanmean's sums; a cell of NaN only is NaN (without nanmean's warning: the filters
    # are the process's, numpy's errstate the thread's)
    known = ~np.isnan(cells)
    total = np.where(known, cells, 0.0).sum(axis=(1, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        return 4.0 * (total / known.sum(axis=(1, 3)))


def _nanmedian_rows(block: np.ndarray) -> np.ndarray:
    """`numpy.nanmedian` along axis 1, NaN for a row without a number (and no warning)."""
    out = np.full(block.shape[0], np.nan)
    some = ~np.isnan(block).all(axis=1)
    if some.any():
        out[some] = np.nanmedian(block[some], axis=1)
    return out


def find_trace(data, *, bins: int | None = None) -> TraceFit:
    """The trace of a raw mosaic (dispersion along axis 1), from its 2x2-cell sums.

    Parameters
    ----------
    data : numpy.ndarray, shape (rows, columns)
        The frame (NaN where a pixel is unusable).
    bins : int, optional
        Bins of columns for the peak search (default one per ~100 columns, 8-64).

    Returns
    -------
    TraceFit

    Raises
    ------
    FrameError
        No trace found (an empty or flat frame): give the rows or the trace.

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.extract.trace import find_trace
    >>> rows, cols = np.mgrid[0:120, 0:800]
    >>> frame = 1000 * np.exp(-0.5 * ((rows - (50 + 0.01 * cols)) / 3.0) ** 2)
    >>> fit = find_trace(frame)
    >>> bool(np.max(np.abs(fit.centre - (50 + 0.01 * np.arange(800)))) < 0.05)
    True
    >>> round(fit.sigma, 1)
    3.0
    """
    data = np.asarray(data, dtype=float)
    ny, nx = data.shape
    if ny < 8 or nx < 16:
        raise FrameError(f"a frame of {ny} x {nx} pixels is too small to find a trace in; "
                         "give the rows (rows=, --rows)")
    return _trace_from_cells([_cell_sums(data)], (ny, nx), lambda lo, hi: (data, 0), bins)


def find_trace_in_rows(read_rows, shape, *, bins: int | None = None,
                       chunk_rows: int | None = None) -> TraceFit:
    """`find_trace` of a frame read a few rows at a time: the same trace, without the
    whole frame in memory.

    Parameters
    ----------
    read_rows : callable
        ``read_rows(start, stop)`` returns rows ``start:stop`` of the frame as a float
        array (NaN where a pixel is unusable).
    shape : tuple of int
        (rows, columns) of the whole frame.
    bins : int, optional
        As for `find_trace`.
    chunk_rows : int, optional
        Rows read at a time for the 2x2-cell sums (default: about 2 million pixels).

    Returns
    -------
    TraceFit
        In the whole frame's rows.

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.extract.trace import find_trace, find_trace_in_rows
    >>> rows, cols = np.mgrid[0:120, 0:800]
    >>> frame = 1000 * np.exp(-0.5 * ((rows - (50 + 0.01 * cols)) / 3.0) ** 2)
    >>> fit = find_trace_in_rows(lambda a, b: frame[a:b], frame.shape, chunk_rows=16)
    >>> bool(np.allclose(fit.centre, find_trace(frame).centre, atol=1e-9))
    True
    """
    ny, nx = (int(n) for n in shape)
    if ny < 8 or nx < 16:
        raise FrameError(f"a frame of {ny} x {nx} pixels is too small to find a trace in; "
                         "give the rows (rows=, --rows)")
    step = max(2, (2**21 // nx) // 2 * 2) if chunk_rows is None else 2 * max(1, chunk_rows // 2)
    cells = np.empty((ny // 2, nx // 2))
    for a in range(0, (ny // 2) * 2, step):
        cells[a // 2:(a + step) // 2] = _cell_sums(np.asarray(read_rows(a, min(a + step, ny)),
                                                              float))

    def band(lo, hi):
        return np.asarray(read_rows(lo, hi), dtype=float), lo

    return _trace_from_cells([cells], (ny, nx), band, bins)


def _band_rows(centre, reach: int, ny: int) -> tuple[int, int]:
    """The rows the pair profiles about ``centre`` reach ``reach`` rows out read."""
    base = np.rint(centre)
    return max(int(base.min()) - reach - 1, 0), min(int(base.max()) + reach + 2, ny)


def _trace_from_cells(holder, shape, band, bins) -> TraceFit:
    """`trace_start` on the 2x2-cell sums (``holder``: a list holding them, emptied here
    so that they are freed), refined on the full-resolution rows about the trace
    (``band(lo, hi)``: (an array holding rows lo:hi, the frame row of its first row))."""
    ny, nx = shape
    n_bins = int(np.clip(nx // 100, 8, 64)) if bins is None else int(bins)
    half = trace_start(holder.pop(), bins=n_bins)
    u = (np.arange(nx, dtype=float) - 0.5) / 2.0  # half-resolution column of each column
    known = np.isfinite(half)
    if not known.any():
        raise FrameError("no trace found in the frame; give the rows (rows=, --rows) or the "
                         "trace (trace=, --trace)")
    cells_x = np.arange(half.size, dtype=float)
    centre = 2.0 * np.interp(u, cells_x[known], half[known]) + 0.5
    if not np.all(np.isfinite(centre)) or centre.min() < 0 or centre.max() > ny - 1:
        raise FrameError("no trace found in the frame (the fitted trace leaves it); give "
                         "the rows (rows=, --rows) or the trace (trace=, --trace)")
    reach = int(min(40, ny // 2 - 1))

    def width(centre):
        data, lo = band(*_band_rows(centre, reach, ny))
        return profile_width(data, centre - lo, reach=reach)

    def checked(sigma):
        if not np.isfinite(sigma) or sigma <= 0:
            raise FrameError("the trace found has no measurable width; give the rows "
                             "(rows=, --rows)")
        return sigma

    sigma = checked(width(centre))
    for _ in range(2):  # the peaks are a start; centroids with a local background
        data, lo = band(*_band_rows(centre, int(np.ceil(8 * sigma)) + 1, ny))
        centre = lo + refine_trace(data, centre - lo, sigma, n_bins=n_bins)
        if not np.all(np.isfinite(centre)):
            raise FrameError("no trace found in the frame (its centroid is undefined); "
                             "give the rows (rows=, --rows) or the trace (trace=, --trace)")
        sigma = checked(width(centre))
    return TraceFit(centre=centre, sigma=sigma)


def trace_start(cells, *, bins: int = 16) -> np.ndarray:
    """A first trace through the peaks of an image's cross-dispersion profiles.

    In each of ``bins`` bins of columns the median over the bin's columns is the profile
    (a cosmic ray or a hot pixel in a few columns does not move it); its peak above the
    profile's median (the background), centred on the rows above half its height, is
    the bin's centre. A quadratic through the bins' centres, with 3-sigma clipping about
    it, is the trace. This is only a start: `find_trace` refines it on the raw rows.

    Parameters
    ----------
    cells : numpy.ndarray, shape (rows, columns)
        The image (dispersion along axis 1; NaN where unusable), e.g. 2x2-cell sums.
    bins : int, optional
        Bins of columns (at least 3 must show a peak).

    Returns
    -------
    numpy.ndarray
        The trace's row at every column (NaN everywhere when no trace is seen).

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.extract.trace import trace_start
    >>> rows, cols = np.mgrid[0:60, 0:400]
    >>> image = 10 + 500 * np.exp(-0.5 * ((rows - (20 + 0.02 * cols)) / 1.5) ** 2)
    >>> start = trace_start(image, bins=8)
    >>> bool(np.max(np.abs(start - (20 + 0.02 * np.arange(400)))) < 0.3)
    True
    """
    cells = np.asarray(cells, dtype=float)
    ny, nx = cells.shape
    nothing = np.full(nx, np.nan)
    edges = np.linspace(0, nx, int(bins) + 1).astype(int)
    rows = np.arange(ny, dtype=float)
    xs, ys = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        if b <= a:
            continue
        block = cells[:, a:b]
        profile = (np.median(block, axis=1) if np.isfinite(block).all()
                   else _nanmedian_rows(block))
        ok = np.isfinite(profile)
        if ok.sum() < 3:
            continue
        excess = np.where(ok, profile - np.median(profile[ok]), 0.0)
        peak = int(np.argmax(excess))
        if not excess[peak] > 0:
            continue
        lo, hi = peak, peak  # the rows above half the peak, contiguous with it
        while lo > 0 and excess[lo - 1] > 0.5 * excess[peak]:
            lo -= 1
        while hi < ny - 1 and excess[hi + 1] > 0.5 * excess[peak]:
            hi += 1
        w = excess[lo:hi + 1]
        xs.append(0.5 * (a + b - 1))  # the bin's mean column
        ys.append(float(np.sum(w * rows[lo:hi + 1]) / np.sum(w)))
    if len(xs) < 3:
        return nothing
    xs, ys = np.array(xs), np.array(ys)
    degree = min(2, xs.size - 1)
    keep = np.ones(xs.size, bool)
    for _ in range(5):
        coef = np.polyfit(xs[keep], ys[keep], degree)
        resid = ys - np.polyval(coef, xs)
        # 1.4826 MAD about the fit (zero), not about the residuals' median as
        # astropy's mad_std takes it
        scatter = 1.4826 * np.median(np.abs(resid[keep])) + 0.05
        new = np.abs(resid) < 3 * scatter
        if new.sum() <= degree + 1 or np.array_equal(new, keep):
            break
        keep = new
    return np.polyval(coef, np.arange(nx, dtype=float))


def refine_trace(data, centre, sigma: float, *, n_bins: int = 16) -> np.ndarray:
    """The trace through background-subtracted centroids of the colour-neutral profile.

    In each bin of columns the pair sums about the trace are averaged; a straight line
    through the profile's outskirts (4-8 widths out) is the local background (scattered
    light); the centroid within ±3 widths, iterated, is the bin's centre. A quadratic
    through the bins' centres, with 3-sigma clipping, is the new trace. ``data`` may
    hold only the rows the profiles reach (``centre`` in its rows).
    """
    nx = data.shape[1]
    reach = int(np.ceil(8 * sigma)) + 1
    edges = np.linspace(0, nx, n_bins + 1).astype(int)
    xs, cs = [], []
    flat = (_flat_pair_bins(data, float(centre[0]), reach, edges)
            if nx and np.all(centre == centre[0]) else None)
    for i, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
        grid, prof, offset = (_pair_profile(data[:, a:b], centre[a:b], reach)
                              if flat is None else flat[i])
        ok = np.isfinite(prof)
        outer = ok & (np.abs(grid) >= 4 * sigma)
        if outer.sum() < 4 or ok.sum() < 8:
            continue
        line = np.polyfit(grid[outer], prof[outer], 1)
        resid = np.where(ok, prof - np.polyval(line, grid), 0.0)
        shift = 0.0
        for _ in range(3):
            inside = np.abs(grid - shift) <= 3 * sigma
            w = np.clip(resid, 0.0, None) * inside
            if w.sum() <= 0:
                break
            # the pairs' own offsets: a trace parallel to the rows puts all pairs of a
            # grid point at one fractional offset, which the grid would round by 0.25 px
            shift = float(np.sum(w * offset) / w.sum())
        if w.sum() > 0:
            xs.append(0.5 * (a + b - 1))
            cs.append(float(np.mean(centre[a:b])) + shift)
    if len(xs) < 4:
        return centre
    xs, cs = np.array(xs), np.array(cs)
    keep = np.ones(xs.size, bool)
    for _ in range(3):
        coef = np.polyfit(xs[keep], cs[keep], 2)
        resid = cs - np.polyval(coef, xs)
        # 1.4826 MAD about the fit (zero), not about the residuals' median as
        # astropy's mad_std takes it
        scatter = 1.4826 * np.median(np.abs(resid[keep])) + 1e-3
        new = np.abs(resid) < 3 * scatter
        if new.sum() < 4 or np.array_equal(new, keep):
            break
        keep = new
    return np.polyval(coef, np.arange(nx, dtype=float))


def _pair_profile(data, centre, reach):
    """Colour-neutral pair sums d[r] + d[r+1] about the trace: (offsets on a 0.5-px grid,
    summed profile, the mean offset of each grid point's pairs)."""
    ny, nx = data.shape
    if nx and np.all(centre == centre[0]):  # a trace along the rows: whole rows summed
        return _flat_pair_profile(data, float(centre[0]), reach)
    base = np.rint(centre).astype(int)
    offsets = np.arange(-reach, reach)
    rows = base[None, :] + offsets[:, None]
    ok = (rows >= 0) & (rows + 1 < ny)
    rows_c = np.clip(rows, 0, ny - 2)
    cols = np.arange(nx)[None, :]
    pair = data[rows_c, cols] + data[rows_c + 1, cols]
    pair = np.where(ok, pair, np.nan)
    # position of each pair (r + 0.5) relative to the trace centre, binned to 0.5 px
    pos = rows + 0.5 - centre[None, :]
    grid = np.arange(-reach, reach + 0.5, 0.5)
    index = np.clip(np.rint((pos - grid[0]) / 0.5).astype(int), 0, grid.size - 1)
    good = np.isfinite(pair)
    total = np.bincount(index[good], pair[good], grid.size)
    count = np.bincount(index[good], None, grid.size)
    where = np.bincount(index[good], pos[good], grid.size)
    with np.errstate(invalid="ignore", divide="ignore"):
        return grid, total / count, np.where(count > 0, where / count, grid)


def _flat_pair_profile(data, centre: float, reach):
    """`_pair_profile` for one centre at every column: each offset is one grid point."""
    ny = data.shape[0]
    rows = int(np.rint(centre)) + np.arange(-reach, reach)
    ok = (rows >= 0) & (rows + 1 < ny)
    rows_c = np.clip(rows, 0, ny - 2)
    pair = data[rows_c] + data[rows_c + 1]
    good = np.isfinite(pair) & ok[:, None]
    pos = rows + 0.5 - centre
    grid = np.arange(-reach, reach + 0.5, 0.5)
    index = np.clip(np.rint((pos - grid[0]) / 0.5).astype(int), 0, grid.size - 1)
    n_good = np.count_nonzero(good, axis=1).astype(float)
    total = np.bincount(index, np.sum(np.where(good, pair, 0.0), axis=1), grid.size)
    count = np.bincount(index, n_good, grid.size)
    where = np.bincount(index, pos * n_good, grid.size)
    with np.errstate(invalid="ignore", divide="ignore"):
        return grid, total / count, np.where(count > 0, where / count, grid)


def _flat_pair_bins(data, centre: float, reach, edges):
    """`_flat_pair_profile` of each bin of columns ``edges[i]:edges[i + 1]`` (the pair
    sums formed once for all bins; each bin's sums over its own columns)."""
    ny = data.shape[0]
    rows = int(np.rint(centre)) + np.arange(-reach, reach)
    ok = (rows >= 0) & (rows + 1 < ny)
    rows_c = np.clip(rows, 0, ny - 2)
    pair = data[rows_c] + data[rows_c + 1]
    good = np.isfinite(pair) & ok[:, None]
    kept = np.where(good, pair, 0.0)
    pos = rows + 0.5 - centre
    grid = np.arange(-reach, reach + 0.5, 0.5)
    index = np.clip(np.rint((pos - grid[0]) / 0.5).astype(int), 0, grid.size - 1)
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        n_good = np.count_nonzero(good[:, a:b], axis=1).astype(float)
        total = np.bincount(index, np.sum(kept[:, a:b], axis=1), grid.size)
        count = np.bincount(index, n_good, grid.size)
        where = np.bincount(index, pos * n_good, grid.size)
        with np.errstate(invalid="ignore", divide="ignore"):
            out.append((grid, total / count, np.where(count > 0, where / count, grid)))
    return out


def _outer_gradient(grid, prof, outer, level):
    """The background under a profile: ``level`` (the outer parts' median), or, when
    the outer parts on the two sides differ by more than 5 standard errors (a sky or
    glow with a gradient across the rows), the straight line through their means."""
    sides = [outer & (grid < 0), outer & (grid > 0)]
    if min(int(side.sum()) for side in sides) < 3:
        return level
    means = [float(np.mean(prof[side])) for side in sides]
    errors = [float(np.std(prof[side], ddof=1)) / np.sqrt(side.sum()) for side in sides]
    if abs(means[1] - means[0]) <= 5.0 * np.hypot(*errors):
        return level
    at = [float(np.mean(grid[side])) for side in sides]
    slope = (means[1] - means[0]) / (at[1] - at[0])
    return means[0] + slope * (grid - at[0])


def profile_width(data, centre, *, reach: int | None = None) -> float:
    """RMS width (pixels) of the cross-dispersion profile about the trace ``centre``.

    The colour-neutral pair sums are averaged in the trace's frame, a constant
    background (the median of the outer fifth) removed, and the second moment taken
    within ±4 widths, iterated; the pair sum's own spread (1/4 px²) is subtracted. A
    background whose two sides differ (a gradient across the rows) is taken as the line
    through them.
    """
    data = np.asarray(data, dtype=float)
    centre = np.asarray(centre, dtype=float)
    reach = int(min(40, data.shape[0] // 2 - 1)) if reach is None else int(reach)
    if reach < 2:
        return float("nan")
    grid, prof, _ = _pair_profile(data, centre, reach)
    ok = np.isfinite(prof)
    if ok.sum() < 5:
        return float("nan")
    outer = ok & (np.abs(grid) >= 0.8 * reach)
    background = float(np.median(prof[outer])) if outer.any() else float(np.nanmin(prof))
    background = _outer_gradient(grid, prof, outer, background)
    w = np.where(ok, np.clip(prof - background, 0.0, None), 0.0)
    sigma = max(reach / 4.0, 1.0)
    for _ in range(6):
        inside = np.abs(grid) <= 4.0 * sigma
        ww = w * inside
        if ww.sum() <= 0:
            return float("nan")
        mean = np.sum(ww * grid) / ww.sum()
        var = np.sum(ww * (grid - mean) ** 2) / ww.sum() - 0.25
        sigma = float(np.sqrt(max(var, 0.01)))
    return sigma


def centroid_drift(block, bad, *, n_bins: int = 16) -> float:
    """How far (pixels) the profile's centroid moves across a fixed window's columns.

    ``block`` holds the window's rows (all columns), ``bad`` its unusable pixels. The
    centroid of the colour-neutral pair sums in each of ``n_bins`` bins of columns;
    returned: the largest minus the smallest.
    """
    data = np.where(bad, 0.0, np.asarray(block, dtype=float))
    if data.shape[0] < 4:
        return 0.0
    pair = data[:-1] + data[1:]
    pos = np.arange(pair.shape[0]) + 0.5
    edges = np.linspace(0, pair.shape[1], n_bins + 1).astype(int)
    # every bin's profile at once (each one's sums and median as on its own)
    prof = np.stack([pair[:, a:b].sum(axis=1) for a, b in zip(edges[:-1], edges[1:])])
    prof = np.clip(prof - np.median(prof, axis=1)[:, None], 0.0, None)
    total = prof.sum(axis=1)
    centres = (np.sum(prof * pos[None], axis=1) / np.where(total > 0, total, 1.0))[total > 0]
    return float(np.ptp(centres)) if len(centres) > 1 else 0.0
