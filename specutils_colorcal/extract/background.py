"""The background under the trace, from sidebands, per colour.

A residual bias or dark offset and the spectrograph's scattered light sit under the
trace and, unremoved, are read as colour. They are measured in *sidebands*: rows on
both sides of the trace window, beyond a gap that keeps them clear of the trace's wings.
In a Bayer mosaic a sideband pixel has the colour of its row parity and column parity,
so the background is modelled per colour, as one smooth surface over the frame: a cubic
B-spline along the dispersion (knots every ``smooth`` columns) times a straight line
across it (a constant with a sideband on one side only; a quadratic would follow the
curvature of a glow but triples the estimate's noise under the trace), fitted by
weighted least squares, with 4-sigma clipping, to the
sidebands' pixels averaged over a few rows at every column (cosmic rays and hot pixels
clipped there at 5 robust sigma). One surface through all of a colour's sideband pixels
keeps the estimate's noise low (a background error of 0.1 ADU per pixel already moves a
solution's zero point by ~1 km/s); the surface's covariance gives the variance carried
into the noise model.

A camera whose offset is too low clips the noise at the ADC's floor, and the mean of
clipped values lies above the true level (by 2.4 ADU for a level of 0, a floor 2 ADU
below it and 8 ADU of read noise). Given the ``floor`` and the noise model, the surface
is fitted to the clipped means and each value is then mapped back to the level whose
clipped mean it is (`uncensored_level`: the mean of ``max(X, floor)`` for a normal X).

specreduce's `~specreduce.background.Background` subtracts a background from a
monochrome image; it does not separate the mosaic's colours, whose background levels
differ (each pixel sees the scattered light through its own filter), hence this module.
"""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
from scipy.special import ndtr

__all__ = ["Background", "sideband_rows", "sideband_background", "censored_mean",
           "uncensored_level"]

#: Rows of one parity averaged, at least, into one measurement of a sideband at a column
#: (wide sidebands average more: at most four measurements per sideband and column).
_ROWS_PER_POINT = 8


@dataclasses.dataclass(frozen=True)
class Background:
    """The background of a trace window.

    Attributes
    ----------
    per_pixel : numpy.ndarray, shape (h, n)
        Background (frame units) at every window pixel.
    variance : numpy.ndarray, shape (h, n)
        Variance of that estimate at every window pixel (frame units²).
    level : dict
        Median background per pixel of each colour label (``R``, ``G1``, ``G2``, ``B``).
    n_bands : int
        Sidebands used (1 or 2).
    surfaces : tuple of dict
        Each colour's fitted surface (``p``, ``q``: its row and column parity; its
        spline ``knots``, the row scaling ``y0``, ``y_scale``, ``n_y`` powers and
        ``root``, a square root of the coefficients' covariance, and the spline's
        ``basis`` at the columns of parity ``q``): what `slot_modes` needs.
    slope : numpy.ndarray, shape (h, n)
        d(background)/d(surface) at every window pixel (1 unless the clipping at the
        ADC's floor was corrected).
    """

    per_pixel: np.ndarray
    variance: np.ndarray
    level: dict
    n_bands: int
    surfaces: tuple = ()
    slope: np.ndarray | None = None

    def slot_modes(self, used, row_index) -> np.ndarray:
        """The estimate's uncertainty as independent unit modes of the slot sums.

        The error of the background summed over a sample slot's ``used`` pixels is
        ``Σ_m z_m M[m]`` with independent ``z_m ~ N(0, 1)``: ``M`` (modes, 2, n) in
        frame units. Correlated along the dispersion, it enters the fit as a nuisance
        term with these modes and unit priors, so that the solution's covariance
        carries it exactly.

        Parameters
        ----------
        used : numpy.ndarray of bool, shape (h, n)
            The window pixels summed.
        row_index : numpy.ndarray, shape (h, n)
            Their rows.
        """
        from scipy.interpolate import BSpline

        used = np.asarray(used, bool)
        slope = np.ones(used.shape) if self.slope is None else self.slope
        n = used.shape[1]
        cols = np.arange(n)
        row_index = np.broadcast_to(row_index, used.shape)
        # a row index per row (a window on whole rows): the rows' powers once per row
        by_row = row_index[:, :1] if row_index.strides[1] == 0 else None
        out = np.zeros((sum(surf["root"].shape[1] for surf in self.surfaces), 2, n))
        start = 0  # (each surface's modes in their rows of one array)
        for surf in self.surfaces:
            p, q, n_y = surf["p"], surf["q"], surf["n_y"]
            sel = cols[q::2]
            rows = by_row if by_row is not None else row_index[:, q::2]
            some = np.any(rows % 2 == p, axis=1)  # the rows of parity p
            rows = rows[some]
            take = used[:, q::2][some] & (rows % 2 == p)
            u = (rows - surf["y0"]) / surf["y_scale"]
            w = np.where(take, slope[:, q::2][some], 0.0)
            sums = np.stack([np.sum(w * u**k, axis=0) for k in range(n_y)])  # (n_y, n_q)
            bx = surf.get("basis")  # (n_q, nb)
            if bx is None or bx.shape[0] != sel.size:
                bx = BSpline.design_matrix(np.clip(sel.astype(float), surf["knots"][0],
                                                   surf["knots"][-1]),
                                           surf["knots"], 3).toarray()
            design = (bx[:, :, None] * sums.T[:, None, :]).reshape(sel.size, -1)
            modes = design @ surf["root"]  # (n_q, m)
            out[start:start + modes.shape[1], p, q::2] = modes.T
            start += modes.shape[1]
        return out


def censored_mean(level, floor: float, sigma, *, step: float = 0.0):
    """Mean of an ADC's reading clipped at ``floor``, for X normal (``level``, ``sigma``).

    With ``step`` the ADC's step, every value below ``floor + step / 2`` reads ``floor``
    (rounding then clipping); the values above read X on average.
    """
    level = np.asarray(level, float)
    a = (floor + 0.5 * step - level) / sigma
    return floor * ndtr(a) + level * ndtr(-a) + sigma * np.exp(-0.5 * a * a) / np.sqrt(2 * np.pi)


def uncensored_level(mean, floor: float, *, gain: float, read_noise: float,
                     step: float = 0.0, iterations: int = 8):
    """(level, d level / d mean): the level whose clipped mean is ``mean``.

    The noise of a pixel at ``level`` (frame units) is its read noise, photon noise and
    rounding, ``sqrt(read_noise² / gain² + level / gain + 1/12)``; Newton steps use the
    derivative of the clipped mean (``P(X > floor)``, plus the terms of the ADC's step
    and of the noise growing with the level); ``step`` is the ADC's step
    (`censored_mean`).

    Examples
    --------
    >>> from specutils_colorcal.extract.background import censored_mean, uncensored_level
    >>> m = censored_mean(0.0, -2.0, 8.0)
    >>> round(float(m), 2)
    2.29
    >>> level, _ = uncensored_level(m, -2.0, gain=1.0, read_noise=8.0)
    >>> abs(float(level)) < 0.3  # the photon noise of the level widens the noise a little
    True
    """
    mean = np.asarray(mean, float)
    level = mean.copy()
    for _ in range(iterations):
        sigma = np.sqrt(read_noise**2 / gain**2 + np.maximum(level, 0.0) / gain + 1.0 / 12.0)
        slope = _censored_slope(level, floor, sigma, step, gain)
        level = level - (censored_mean(level, floor, sigma, step=step) - mean) / slope
    sigma = np.sqrt(read_noise**2 / gain**2 + np.maximum(level, 0.0) / gain + 1.0 / 12.0)
    return level, 1.0 / _censored_slope(level, floor, sigma, step, gain)


def _censored_slope(level, floor, sigma, step, gain):
    """d `censored_mean` / d level, the noise ``sigma`` growing with the level's photon
    noise (``d sigma / d level = 1 / (2 sigma gain)`` above 0); at least 0.05."""
    a = (floor + 0.5 * step - level) / sigma
    density = np.exp(-0.5 * a * a) / np.sqrt(2 * np.pi)
    d_level = ndtr(-a) + density * 0.5 * step / sigma
    d_sigma = density * (1.0 + a * 0.5 * step / sigma)
    return np.maximum(d_level + d_sigma * np.where(level > 0, 0.5 / (sigma * gain), 0.0), 0.05)


def sideband_rows(window_idx, n_cross: int, *, gap: int, width: int):
    """Row indices (width, n) of the lower and upper sidebands of a window, or None.

    A sideband is dropped when fewer than 4 of its rows lie inside the frame at more than
    half of the columns (a band beside a tilted trace may leave the frame at one end);
    rows outside the frame are -1.
    """
    lo = window_idx.min(axis=0)
    hi = window_idx.max(axis=0)
    offsets = np.arange(width)
    bands = []
    for rows in (lo[None, :] - gap - width + offsets[:, None],
                 hi[None, :] + 1 + gap + offsets[:, None]):
        inside = (rows >= 0) & (rows < n_cross)
        if np.mean(inside.sum(axis=0) >= 4) > 0.5:
            bands.append(np.where(inside, rows, -1))
    return bands


def _band_bases(window_idx, n_cross: int, *, gap: int, width: int):
    """The first row (n,) of each sideband kept (`sideband_rows`: rows ``base + k``,
    ``k < width``); 0 at the columns where a band lies wholly outside the frame."""
    bases = []
    for base in (window_idx.min(axis=0) - gap - width, window_idx.max(axis=0) + 1 + gap):
        n_inside = np.clip(np.minimum(base + width, n_cross) - np.maximum(base, 0), 0, width)
        if np.mean(n_inside >= 4) > 0.5:
            bases.append(np.where(n_inside > 0, base, 0))
    return bases


def _finite(values):
    """``np.nan_to_num(values, copy=False)`` (one check when all are finite already)."""
    return values if np.isfinite(values).all() else np.nan_to_num(values, copy=False)


def _quantiles(ordered, count, qs):
    """The ``qs`` quantiles of every column of ``ordered`` (each column sorted, NaN last;
    ``count`` finite values per column), interpolated linearly; NaN without values."""
    top = np.maximum(count - 1, 0)
    cols = np.arange(ordered.shape[1])
    out = []
    for q in qs:
        pos = q * top
        lo = np.floor(pos).astype(int)
        hi = np.minimum(lo + 1, top)
        t = pos - lo
        value = ordered[lo, cols] * (1 - t) + ordered[hi, cols] * t
        out.append(np.where(count > 0, value, np.nan))
    return out


def _band_values(data, bad, base, width: int, parity: int):
    """(values, rows, complete) of a band's pixels of one row ``parity``, shape
    (ceil(w/2), n): NaN where outside the frame or unusable (``base``: the band's first
    row per column); ``complete`` when every value is usable (``values`` may then be a
    view of ``data``)."""
    n_cross = data.shape[0]
    first = (parity - base) % 2
    steps = 2 * np.arange((width + 1) // 2)
    if np.all(base == base[0]):  # the same rows at every column: whole rows are read
        offset = int(first[0]) + steps
        rows = int(base[0]) + offset
        ok = (offset < width) & (rows >= 0) & (rows < n_cross)
        if ok.all():
            part = slice(int(rows[0]), int(rows[-1]) + 1, 2)
            if not bad[part].any():
                return data[part], np.broadcast_to(rows[:, None], data[part].shape), True
        safe = np.where(ok, rows, 0)
        values = np.where(ok[:, None] & ~bad[safe], data[safe], np.nan)
        return values, np.broadcast_to(safe[:, None], values.shape), False
    offset = first[None, :] + steps[:, None]
    rows = base[None, :] + offset
    ok = (offset < width) & (rows >= 0) & (rows < n_cross)
    safe = np.where(ok, rows, 0)
    cols = np.arange(data.shape[1])[None, :]
    values = np.where(ok & ~bad[safe, cols], data[safe, cols], np.nan)
    return values, safe, False


def _sorted_columns(values, complete: bool):
    """Every column of ``values`` (m, n) sorted, NaN last: ``np.sort(values, axis=0)``.

    Integer values (ADUs) sort as 32-bit integers, the columns laid out contiguously
    (the same order, a fraction of the work); other values a float32 holds exactly as
    float32 (the same order); the rest as they are.
    """
    if complete:  # (no NaN)
        with np.errstate(invalid="ignore"):  # (a value no int32 holds fails the check)
            ints = values.astype(np.int32)
        if np.array_equal(ints, values):
            ints = np.ascontiguousarray(ints.T)
            ints.sort(axis=1)
            return ints.T
        narrow = values.astype(np.float32)
        if np.array_equal(narrow, values):
            narrow.sort(axis=0)
            return narrow
    return np.sort(values, axis=0)


def _points(data, bad, base, width: int, parity: int):
    """Clipped means over groups of a band's rows of one parity: (value, count, row), each
    of shape (groups, n); at most four groups per band.

    Values more than 5 robust sigma from a column's median are left out (cosmic rays,
    hot pixels); sigma is the spread of the upper half (84th percentile less the
    median), which noise clipped at the ADC's floor does not shrink.
    """
    values, safe, complete = _band_values(data, bad, base, width, parity)
    n_values, n = values.shape
    count = (np.full(n, n_values) if complete
             else np.count_nonzero(np.isfinite(values), axis=0))
    ordered = _sorted_columns(values, complete)
    med, upper = _quantiles(ordered, count, (0.5, 0.8413))
    scale = np.maximum(np.nan_to_num(upper - med), 0.5)
    cols = np.arange(n)
    top = np.maximum(count - 1, 0)
    with np.errstate(invalid="ignore"):
        # a column keeps all its values when its least and greatest do (|v - med| is
        # largest at one of them); the others (cosmic rays, hot pixels) are clipped
        whole = (count == n_values) & (np.abs(ordered[0] - med) <= 5.0 * scale) \
            & (np.abs(ordered[top, cols] - med) <= 5.0 * scale)
    clip = np.nonzero(~whole)[0]
    with np.errstate(invalid="ignore"):
        keep = np.abs(values[:, clip] - med[None, clip]) <= 5.0 * scale[clip]
    kept = np.where(keep, values[:, clip], 0.0)
    rows = np.where(keep, safe[:, clip], 0.0)
    step = max(_ROWS_PER_POINT, int(np.ceil(n_values / 4)))
    out = []
    for start in range(0, n_values, step):
        part = slice(start, start + step)
        n_kept = np.full(n, float(min(step, n_values - start)))
        total = np.sum(values[part], axis=0)
        row_sum = (np.full(n, float(np.sum(safe[part, 0]))) if safe.strides[1] == 0
                   else np.sum(safe[part], axis=0).astype(float))  # (the same rows: once)
        n_kept[clip] = np.count_nonzero(keep[part], axis=0)
        total[clip] = np.sum(kept[part], axis=0)
        row_sum[clip] = np.sum(rows[part], axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):  # none kept: NaN
            out.append((total / n_kept, n_kept, row_sum / n_kept))
    return [np.array(item) for item in zip(*out)]


def _nanmedian(values) -> float:
    """`numpy.nanmedian` of all ``values``, NaN when none is a number (without numpy's
    warning, which only the process-wide filters could silence)."""
    values = np.asarray(values, dtype=float)
    return float(np.nanmedian(values)) if (~np.isnan(values)).any() else float("nan")


#: The cubic splines' bases of the last few (columns, knots) asked: a frame of the same
#: size and knot spacing has the same basis from fit to fit (kept read-only, so fits in
#: several threads share them; the lock keeps the eviction of one from another's insert).
_BASES: dict = {}
_BASES_LOCK = threading.Lock()


def spline_basis(cols, knots) -> np.ndarray:
    """The cubic B-spline basis (dense, read-only) at ``cols`` (clipped to the knots)."""
    key = (np.asarray(cols, float).tobytes(), np.asarray(knots, float).tobytes())
    bx = _BASES.get(key)
    if bx is None:
        from scipy.interpolate import BSpline

        bx = BSpline.design_matrix(np.clip(cols, knots[0], knots[-1]), knots, 3).toarray()
        bx.setflags(write=False)
        with _BASES_LOCK:
            for oldest in list(_BASES)[:max(len(_BASES) - 7, 0)]:
                del _BASES[oldest]
            _BASES[key] = bx
    return bx


def _separable_normal(bx, s):
    """``Σ_c bx[c, i] s[c, k, l] bx[c, j]`` as the (i k, j l) matrix: one product of the
    basis with itself per (k, l), weighted by ``s[:, k, l]`` (the same sums)."""
    nb, n_y = bx.shape[1], s.shape[1]
    out = np.empty((nb, n_y, nb, n_y))
    for k in range(n_y):
        for m in range(n_y):
            out[:, k, :, m] = (bx * s[:, k, m][:, None]).T @ bx
    return out.reshape(nb * n_y, nb * n_y)


def _surface(cols, y, value, weight, out_range, *, smooth: float, degree_y: int,
             bases=None):
    """The clipped weighted LSQ surface through points on a grid (groups, columns): the
    points of column ``cols[c]`` at rows ``y[:, c]``; ``out_range`` the (first, last)
    column it is wanted at (None: the points'). A dict (``knots``, ``y0``, ``y_scale``,
    ``n_y``, ``coef``, ``cov``, ``root``: what `Background.slot_modes` needs, and the
    spline ``basis`` at ``cols``) or, without enough points, None. ``bases``: a dict
    keeping the splines' bases for the surfaces that share columns and knots.

    The design is separable (the spline at a point's column times powers of its row),
    so the normal equations are sums over columns of small outer products.
    """
    ok = np.isfinite(value) & np.isfinite(y) & (weight > 0)
    if ok.sum() < 8:
        return None
    xs = np.broadcast_to(cols, ok.shape)[ok]
    lo, hi = float(xs.min()), float(xs.max())
    if out_range is not None:
        lo, hi = min(out_range[0], lo), max(out_range[1], hi)
    n_inner = max(int((hi - lo) // max(smooth, 1.0)) - 1, 0)
    knots = np.concatenate([[lo] * 4, np.linspace(lo, hi, n_inner + 2)[1:-1], [hi] * 4])
    y0, y_scale = float(np.mean(y[ok])), max(float(np.ptp(y[ok])), 1.0)
    key = (cols.tobytes(), knots.tobytes())
    bx = None if bases is None else bases.get(key)
    if bx is None:
        bx = spline_basis(cols, knots)
        if bases is not None:
            bases[key] = bx
    nb, n_y = bx.shape[1], degree_y + 1
    n_coef = nb * n_y
    u = np.where(ok, (y - y0) / y_scale, 0.0)
    powers = np.stack([u**k for k in range(n_y)])  # (n_y, groups, columns)
    yv = np.where(ok, value, 0.0)
    w = np.where(ok, weight, 0.0)
    sqrt_w = np.sqrt(w)
    use = ok
    for _ in range(4):
        wu = np.where(use, w, 0.0)
        # Σ over a column's points of w u^k u^l and of w y u^k
        s = np.einsum("kgc,lgc,gc->ckl", powers, powers, wu)
        t = np.einsum("kgc,gc->ck", powers, wu * yv)
        normal = _separable_normal(bx, s)
        normal += 1e-9 * np.trace(normal) / n_coef * np.eye(n_coef)
        coef = np.linalg.solve(normal, (bx.T @ t).ravel())
        along = bx @ coef.reshape(nb, n_y)  # (columns, n_y)
        model = np.sum(along.T[:, None, :] * powers, axis=0)
        resid = np.where(ok, (yv - model) * sqrt_w, 0.0)
        # 1.4826 MAD about the model (zero), not about the residuals' median as
        # astropy's mad_std takes it
        scale = 1.4826 * np.median(np.abs(resid[use])) + 1e-12
        new = ok & (np.abs(resid) < 4.0 * scale)
        if np.array_equal(new, use) or new.sum() < n_coef + 2:
            break
        use = new
    dof = max(int(use.sum()) - n_coef, 1)
    chi2 = float(np.sum(resid[use] ** 2))
    cov = np.linalg.inv(normal) * max(chi2 / dof, 1e-12)
    w, v = np.linalg.eigh(0.5 * (cov + cov.T))
    keep = w > 1e-9 * max(float(w.max()), 1e-300)
    root = v[:, keep] * np.sqrt(w[keep])[None, :]
    return {"knots": knots, "y0": y0, "y_scale": y_scale, "n_y": n_y, "coef": coef,
            "cov": cov, "root": root, "basis": bx}


def _basis_quadratic(bx, cov):
    """``m[c, k, l] = Σ_ij bx[c, i] cov[i, k, j, l] bx[c, j]`` (``bx C bxᵀ`` per column
    and pair of row powers): a product with the basis per pair."""
    n_y = cov.shape[1]
    m = np.empty((bx.shape[0], n_y, n_y))
    for k in range(n_y):
        for m_ in range(n_y):
            m[:, k, m_] = np.einsum("cj,cj->c", bx @ cov[:, k, :, m_], bx)
    return m


def _evaluate(surf, rows):
    """(value, variance) of a surface at ``rows`` (m, columns) of its columns."""
    bx, n_y = surf["basis"], surf["n_y"]
    nb = bx.shape[1]
    u = (rows - surf["y0"]) / surf["y_scale"]
    powers = [u**k for k in range(n_y)]
    along = bx @ surf["coef"].reshape(nb, n_y)  # (columns, n_y)
    val = along[None, :, 0] * powers[0]
    for k in range(1, n_y):
        val = val + along[None, :, k] * powers[k]
    # the covariance of (value at a column, its row slope, ...): bx C bxᵀ per column
    m = _basis_quadratic(bx, surf["cov"].reshape(nb, n_y, nb, n_y))
    var = np.zeros(u.shape)
    for k in range(2 * n_y - 1):  # Σ_(i+j=k) m_ij u^k
        term = sum(m[:, i, k - i] for i in range(max(0, k - n_y + 1), min(k, n_y - 1) + 1))
        var = var + term[None, :] * (u**k if k else 1.0)
    return val, var


def sideband_background(data, bad, window_idx, labels, *, rows=None, gap: int = 3,
                        width: int = 16, smooth: int = 512, floor: float | None = None,
                        step: float = 0.0, gain: float = 1.0,
                        read_noise: float = 0.0) -> Background | None:
    """The per-colour background of a window from its sidebands (None without any).

    Parameters
    ----------
    data : numpy.ndarray, shape (rows, columns)
        The frame (dispersion along axis 1).
    bad : numpy.ndarray of bool
        Unusable pixels of the frame.
    window_idx : numpy.ndarray of int, shape (h, n) or (h, 1)
        The window's rows at every column.
    labels : numpy.ndarray of int, shape (2, 2)
        Colour label index (into ``LABELS``) of the 2x2 cell, ``[row parity, column
        parity]``.
    rows : numpy.ndarray of int, shape (m, n), optional
        The rows at which to give the background (default the window's).
    gap, width : int
        Rows between the window and a sideband, and rows in a sideband.
    smooth : int
        Knot spacing (columns) of the background's spline along the dispersion.
    floor : float, optional
        The ADC's floor (frame units) when it clips the noise: the levels are corrected
        for the clipping (`uncensored_level`) with the noise model ``gain`` (e-/count)
        and ``read_noise`` (e-) and the ADC's ``step`` (frame units).
    """
    n_cross, n = data.shape
    idx = np.broadcast_to(window_idx, (window_idx.shape[0], n))
    bands = _band_bases(idx, n_cross, gap=gap, width=width)
    if not bands:
        return None
    at = idx if rows is None else np.broadcast_to(rows, (np.shape(rows)[0], n))
    cols = np.arange(n, dtype=float)
    per_pixel = np.zeros(at.shape)
    variance = np.zeros(at.shape)
    slopes = np.ones(at.shape) if floor is not None else np.broadcast_to(1.0, at.shape)
    names = ("R", "G1", "G2", "B")
    level = {}
    surfaces = []
    bases = {}
    for p in (0, 1):
        pts = [_points(data, bad, base, width, p) for base in bands]
        value = np.concatenate([v for v, _, _ in pts])
        count = np.concatenate([c for _, c, _ in pts])
        ypos = np.concatenate([r for _, _, r in pts])
        n_groups = value.shape[0]
        degree_y = min(1 if len(bands) == 2 else 0, max(n_groups - 1, 0))
        for q in (0, 1):
            sel = slice(q, None, 2)
            sub = at[:, sel]  # the rows wanted at this column parity; this row parity's:
            target = (np.broadcast_to(sub[:, :1] % 2 == p, sub.shape) if sub.strides[1] == 0
                      else sub % 2 == p)  # (a row index per row: the parity once per row)
            wanted = cols[sel][target.any(axis=0)]
            surf = _surface(cols[sel], ypos[:, sel], value[:, sel], count[:, sel],
                            (float(wanted.min()), float(wanted.max())) if wanted.size
                            else None, smooth=float(smooth), degree_y=degree_y,
                            bases=bases)
            if surf is None:
                points = value[:, sel]
                flat = float(np.nanmedian(points)) if np.isfinite(points).any() else 0.0
                val, var = np.full(int(target.sum()), flat), np.zeros(int(target.sum()))
            else:
                some = target.any(axis=1)  # (the rows of this parity only)
                # a row index per row (a window on whole rows): the surface's row terms
                # once per row, spread along it
                at_rows = sub[some][:, :1] if sub.strides[1] == 0 else sub[some]
                val, var = (item[target[some]] for item in _evaluate(surf, at_rows))
                surf = {k: v for k, v in surf.items() if k not in ("coef", "cov")}
                surfaces.append(dict(surf, p=p, q=q))
            if floor is not None:
                val, slope = uncensored_level(val, floor, gain=gain, read_noise=read_noise,
                                              step=step)
                var = var * slope**2
                slopes[:, sel][target] = slope
            per_pixel[:, sel][target] = val
            variance[:, sel][target] = var
            level[names[int(labels[p, q])]] = _nanmedian(val if val.size else value[:, sel])
    return Background(per_pixel=_finite(per_pixel), variance=_finite(variance),
                      level=level, n_bands=len(bands), surfaces=tuple(surfaces),
                      slope=slopes)
