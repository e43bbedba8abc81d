"""Compact sources in a frame: the zero-order image of a slitless spectrum, found and masked.

A slitless spectrograph (a grating in front of a camera) records, besides the star's
spectrum, its undispersed zero-order image: a compact, bright source that may fall on
the trace or in its sidebands. Left in, it adds light to a few dozen columns that the
colour model cannot hold, and pulls the background estimate nearby.

`find_compact_sources` finds it on the colour-neutral image of the 2x2-cell sums: each
cell row has its medians along the dispersion (over bins of 21 cells) removed, which
leaves the trace (smooth along the dispersion) and the sky (smooth) out; cells more
than `DETECTION_SIGMA` times the local robust scatter (per bin) above it, connected over at
least `MIN_CELLS` cells and peaking above `PEAK_SIGMA`, are a compact source when they
are round (RMS sizes along and
across within a factor `ELONGATION`: a narrow trace crossing the cell rows leaves ridges
along the dispersion; a cosmic ray or a hot pixel covers one or two cells). A source as
wide as a good part of a median bin (FWHM above ~6 px) lifts its bins' medians and
scatter and stays below `PEAK_SIGMA`: each round candidate that does is measured again
with its neighbourhood (its rows and as many on each side, three times its extent along
the dispersion) left out of its rows' medians and scatter, which finds zero orders of
FWHM up to ~10-12 px on the trace. Each
source's centre and RMS size come from its moments, and `compact_mask` masks a disc
about it out to where it falls to the noise, plus two pixels. The pixels masked are
counted as ``masked`` by the extraction and the sources listed in its
``compact_sources`` (and in a solution's ``quality["masked_sources"]``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["CompactSource", "find_compact_sources", "compact_mask", "DETECTION_SIGMA",
           "MIN_CELLS", "PEAK_SIGMA", "ELONGATION"]

#: Detection threshold of a compact source's cells (robust sigma of its cell row).
DETECTION_SIGMA = 8.0
#: Connected cells above the threshold that make a compact source.
MIN_CELLS = 9
#: The least peak (robust sigma of its cell row) of a compact source.
PEAK_SIGMA = 40.0

#: Largest ratio of a compact source's RMS sizes along and across the dispersion.
ELONGATION = 2.0

_MEDIAN_CELLS = 21


@dataclasses.dataclass(frozen=True)
class CompactSource:
    """A compact source: its centre (row, column of the frame, the dispersion along
    axis 1), RMS size and the radius masked (pixels), and its peak in units of the
    detection noise."""

    row: float
    column: float
    sigma: float
    radius: float
    peak_sigma: float

    def as_dict(self) -> dict:
        """The source as plain numbers (for a solution's quality)."""
        return {k: float(v) for k, v in dataclasses.asdict(self).items()}


def _cells(data, bad):
    ny, nx = (data.shape[0] // 2) * 2, (data.shape[1] // 2) * 2
    d = np.where(bad[:ny, :nx], np.nan, data[:ny, :nx]).reshape(ny // 2, 2, nx // 2, 2)
    known = np.isfinite(d).sum(axis=(1, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        return 4.0 * np.nansum(d, axis=(1, 3)) / known if np.isnan(d).any() else \
            d.sum(axis=(1, 3))


def _smooth_rows(cells):
    """Every cell row's medians over bins of `_MEDIAN_CELLS` cells, linear between the
    bins' centres (constant beyond the first and the last)."""
    h, m = cells.shape
    n_bins = m // _MEDIAN_CELLS
    used = n_bins * _MEDIAN_CELLS
    start = (m - used) // 2
    ordered = np.sort(cells[:, start:start + used].reshape(h, n_bins, _MEDIAN_CELLS),
                      axis=2)  # NaN (unusable cells) last
    count = np.count_nonzero(np.isfinite(ordered), axis=2)
    lo = np.clip((count - 1) // 2, 0, _MEDIAN_CELLS - 1)[..., None]
    hi = np.clip(count // 2, 0, _MEDIAN_CELLS - 1)[..., None]
    med = 0.5 * (np.take_along_axis(ordered, lo, 2) + np.take_along_axis(ordered, hi, 2))[..., 0]
    known = count >= _MEDIAN_CELLS // 2  # a bin mostly unusable takes its neighbours'
    centres = start + _MEDIAN_CELLS * (np.arange(n_bins) + 0.5) - 0.5
    cols = np.arange(m, dtype=float)
    return np.array([np.interp(cols, centres[k], row[k]) if k.any() else np.full(m, np.nan)
                     for row, k in zip(med, known)])


def find_compact_sources(data, bad, *, max_sources: int = 4) -> list[CompactSource]:
    """The compact sources of a frame (dispersion along axis 1), brightest first.

    Parameters
    ----------
    data : numpy.ndarray, shape (rows, columns)
        The frame.
    bad : numpy.ndarray of bool
        Unusable pixels (left out).
    max_sources : int
        At most this many are returned.

    Returns
    -------
    list of CompactSource

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.extract.compact import find_compact_sources
    >>> rng = np.random.default_rng(1)
    >>> y, x = np.mgrid[:40, :200]
    >>> frame = rng.normal(100.0, 3.0, (40, 200))
    >>> frame += 2000.0 * np.exp(-0.5 * ((x - 60.0) ** 2 + (y - 21.0) ** 2) / 2.5 ** 2)
    >>> [(round(s.row), round(s.column)) for s in
    ...  find_compact_sources(frame, np.zeros(frame.shape, bool))]
    [(21, 60)]
    """
    cells = _cells(np.asarray(data, dtype=float), np.asarray(bad, bool))
    if cells.shape[0] < 3 or cells.shape[1] < 2 * _MEDIAN_CELLS or \
            not np.isfinite(cells).any():
        return []
    resid, z = _significance(cells, cells)
    found, faint = _sources(resid, z)
    if faint:
        # A source as wide as a good part of a median bin (FWHM above ~6 px) lifts its
        # bins' median and scatter and stays below the peak threshold: its neighbourhood
        # is left out of its rows' medians and it is measured again.
        quiet = cells.copy()
        for r0, r1, c0, c1 in faint:
            quiet[r0:r1, c0:c1] = np.nan
        resid, z = _significance(cells, quiet)
        found, _ = _sources(resid, z)
    found.sort(key=lambda s: -s.peak_sigma)
    return found[:max_sources]


def _significance(cells, quiet):
    """(residual, significance) of ``cells`` about their rows' medians along the
    dispersion and the local robust scatter, both measured on ``quiet`` (the cells with
    the neighbourhoods of faint candidates left out, NaN)."""
    base = _smooth_rows(quiet)
    resid = np.where(np.isfinite(cells) & np.isfinite(base), cells - base, 0.0)
    quiet_resid = np.where(np.isfinite(quiet) & np.isfinite(base), np.abs(resid), np.nan)
    # the local scatter (the trace's photon noise changes along it)
    scatter = 1.4826 * _smooth_rows(quiet_resid)
    level = float(np.max(np.abs(base), where=np.isfinite(base), initial=0.0))
    scatter = np.maximum(np.nan_to_num(scatter), 1e-12 + 1e-9 * level)
    return resid, resid / scatter


def _sources(resid, z):
    """(the compact sources of the significance map ``z``, the boxes (row and column
    ranges, in cells) about the round candidates too faint to count)."""
    from scipy import ndimage

    labels, n = ndimage.label(z > DETECTION_SIGMA)
    if not n:
        return [], []
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    found, faint = [], []
    for k in np.flatnonzero(sizes >= MIN_CELLS):
        if k == 0:
            continue
        # its shape from the cells detected (a ridge along a tilted trace is long)
        rows, cols = np.nonzero(labels == k)
        w = resid[rows, cols]
        total = w.sum()
        yc, xc = (w * rows).sum() / total, (w * cols).sum() / total
        vy, vx = (w * (rows - yc) ** 2).sum() / total, (w * (cols - xc) ** 2).sum() / total
        if max(vx, vy) > ELONGATION**2 * max(min(vx, vy), 0.25):
            continue  # a ridge along the trace, not a source
        if z[rows, cols].max() < PEAK_SIGMA:
            # (noise and the residual of a tilted trace's rows: up to ~20; or a wide
            # source whose own light raised the scatter it is measured against)
            # (its rows and as many again on each side: a source split by the trace's
            # rows, where the trace's photon noise hides it, is one source)
            along = max(_MEDIAN_CELLS // 2, 3 * int(cols.max() - cols.min() + 1))
            across = max(3, int(rows.max() - rows.min() + 1))
            faint.append((max(int(rows.min()) - across, 0), int(rows.max()) + 1 + across,
                          max(int(cols.min()) - along, 0), int(cols.max()) + 1 + along))
            continue
        found.append(_measured(resid, z, rows, cols))
    return found, faint


def _measured(resid, z, rows, cols) -> CompactSource:
    """The source of the detected cells ``rows``, ``cols``: its centre and size from the
    moments over its neighbourhood (3 cells about it), its peak and masking radius."""
    r0, r1 = max(rows.min() - 3, 0), min(rows.max() + 4, z.shape[0])
    c0, c1 = max(cols.min() - 3, 0), min(cols.max() + 4, z.shape[1])
    w = np.clip(resid[r0:r1, c0:c1], 0.0, None)
    w = np.where(z[r0:r1, c0:c1] > 2.0, w, 0.0)
    yy, xx = np.mgrid[r0:r1, c0:c1]
    total = w.sum()
    yc, xc = (w * yy).sum() / total, (w * xx).sum() / total
    vy, vx = (w * (yy - yc) ** 2).sum() / total, (w * (xx - xc) ** 2).sum() / total
    var = 0.5 * (vx + vy)
    sigma = 2.0 * np.sqrt(max(var - 1.0 / 12.0, 0.05))  # cells -> pixels
    peak = float(z[r0:r1, c0:c1].max())
    radius = sigma * np.sqrt(2.0 * np.log(max(peak, 2.0))) + 2.0
    return CompactSource(row=float(2 * yc + 0.5), column=float(2 * xc + 0.5),
                         sigma=float(sigma), radius=float(radius), peak_sigma=peak)


def compact_mask(shape, sources) -> np.ndarray:
    """The pixels within each source's ``radius`` of its centre (a boolean mask).

    Examples
    --------
    >>> from specutils_colorcal.extract.compact import CompactSource, compact_mask
    >>> int(compact_mask((20, 20), [CompactSource(10.0, 10.0, 1.0, 3.0, 50.0)]).sum())
    29
    """
    mask = np.zeros(shape, bool)
    for s in sources:
        r0, r1 = max(int(np.floor(s.row - s.radius)), 0), int(np.ceil(s.row + s.radius)) + 1
        c0 = max(int(np.floor(s.column - s.radius)), 0)
        c1 = int(np.ceil(s.column + s.radius)) + 1
        yy, xx = np.mgrid[r0:min(r1, shape[0]), c0:min(c1, shape[1])]
        mask[r0:r1, c0:c1] |= (yy - s.row) ** 2 + (xx - s.column) ** 2 <= s.radius ** 2
    return mask
