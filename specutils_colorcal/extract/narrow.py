"""The profile of a narrow trace, per colour row: each row's share sampled at its centre.

A trace narrower than about a pixel (RMS) puts most of a column's light in one or two
rows, and which of the two colour rows of the mosaic gets the larger part depends on
where the centre falls between them. A tilted trace crosses the rows, so the share of
the even and the odd colour row changes along the dispersion (by a factor of four for a
0.6-pixel profile, 15 % for a 0.9-pixel one): a constant row balance cannot take it,
and the colour ratio that the calibration reads is biased by it.

`fit_narrow_profile` measures the profile's centre and width from the frame's own
pixels, free of the colours: the green pixels sit in both colour rows (G1 in one, G2 in
the other, at neighbouring columns), so the counts of a green pixel are the green flux
(smooth along the dispersion: linear over a few columns) times the Gaussian profile
sampled at its row's centre, ``exp(-0.5 ((row - c(x)) / sigma)²)``, times a constant
balance of the two greens. The centre ``c(x)`` is the trace found plus a quadratic
correction; the fit needs the centre to cross at least two rows (a trace parallel to the
rows shows one phase only, which the row balance of the fit takes). `sampled_shares`
gives every pixel's share of that profile, and
`~specutils_colorcal.extract.profile.slot_weights` each colour row's share from it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["NarrowProfile", "NARROW_SIGMA", "MIN_CROSSING", "sampled_shares",
           "fit_narrow_profile"]

#: Profiles narrower than this (RMS, pixels) are modelled per colour row. (The share of
#: the two colour rows of a Gaussian sampled at whole rows swings along a tilted trace
#: by about ``8 exp(-π² σ² / 2)`` peak to peak: a factor 4 at 0.6 px, 15 % at 0.9 px,
#: 0.2 % at 1.3 px.)
NARROW_SIGMA = 1.3
#: Rows the trace's centre must cross along the frame for the profile to be fitted.
MIN_CROSSING = 2.0

_BIN = 8  # columns over which the green flux is taken as linear


@dataclasses.dataclass(frozen=True)
class NarrowProfile:
    """A narrow trace's profile: its centre (rows, per column) and RMS width (pixels).

    ``centre_shift`` is the largest correction applied to the trace found (pixels).
    """

    centre: np.ndarray
    sigma: float
    centre_shift: float


def sampled_shares(rows, centre, sigma: float) -> np.ndarray:
    """Every pixel's share of a Gaussian profile sampled at its row's centre.

    Parameters
    ----------
    rows : numpy.ndarray, shape (h,) or (h, n)
        Row index of every pixel.
    centre : numpy.ndarray, shape (n,)
        The profile's centre at every column (rows).
    sigma : float
        RMS width (pixels).

    Returns
    -------
    numpy.ndarray, shape (h, n)
        ``exp(-0.5 ((row - centre) / sigma)²)`` (peak 1).

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.extract.narrow import sampled_shares
    >>> np.round(sampled_shares(np.arange(3), np.array([1.0, 1.5]), 0.6), 3)
    array([[0.249, 0.044],
           [1.   , 0.707],
           [0.249, 0.707]])
    """
    rows = np.asarray(rows, dtype=float)
    rows = rows[:, None] if rows.ndim == 1 else rows
    z = (rows - np.asarray(centre, dtype=float)[None, :]) / float(sigma)
    return np.exp(-0.5 * z * z)


def _green_pixels(block, used, grid, cell):
    """(values, rows, columns, row parity) of the usable green pixels of the window."""
    greens = np.isin(cell, (1, 2))  # LABELS index of G1 and G2
    rows = np.broadcast_to(grid[:, None], block.shape)
    cols = np.broadcast_to(np.arange(block.shape[1])[None, :], block.shape)
    sel = used & greens[rows % 2, cols % 2]
    return block[sel], rows[sel].astype(float), cols[sel], (rows[sel] % 2).astype(float)


def _bin_fit(d, g, w, u, b, n_bins):
    """Per bin ``b`` the weighted linear flux ``f0 + f1 u`` of ``d ≈ g (f0 + f1 u)``;
    returns the model at every pixel."""
    def s(values):
        return np.bincount(b, weights=values, minlength=n_bins)

    wg = w * g
    s00, s01, s11 = s(wg * g), s(wg * g * u), s(wg * g * u * u)
    r0, r1 = s(wg * d), s(wg * d * u)
    det = s00 * s11 - s01 * s01
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = det > 1e-12 * np.maximum(s00 * s11, 1e-300)
        f0 = np.where(ok, (r0 * s11 - r1 * s01) / det, np.where(s00 > 0, r0 / s00, 0.0))
        f1 = np.where(ok, (s00 * r1 - s01 * r0) / det, 0.0)
    return g * (f0[b] + f1[b] * u)


def fit_narrow_profile(block, used, grid, cell, centre, sigma: float, *, gain: float,
                       read_noise: float) -> NarrowProfile | None:
    """The centre and width of a narrow trace from its green pixels (None: not fitted).

    Parameters
    ----------
    block : numpy.ndarray, shape (h, n)
        The window's counts, background subtracted, on the rows ``grid``.
    used : numpy.ndarray of bool, shape (h, n)
        The pixels to use (inside the window, not excluded).
    grid : numpy.ndarray of int, shape (h,)
        Row index of each of the block's rows.
    cell : numpy.ndarray, shape (2, 2)
        Index into ``LABELS`` of the CFA cell's colours, ``[row parity, column parity]``.
    centre : numpy.ndarray, shape (n,)
        The trace found (rows).
    sigma : float
        Its width measured (pixels), the start.
    gain, read_noise : float
        The noise model (e-/count, e-).

    Returns
    -------
    NarrowProfile or None
        None when the profile is not narrow, the trace crosses fewer than
        `MIN_CROSSING` rows, or the fit does not hold.
    """
    from scipy.optimize import least_squares

    centre = np.asarray(centre, dtype=float)
    if not (0.0 < sigma < NARROW_SIGMA) or np.ptp(centre) < MIN_CROSSING:
        return None
    d, r, x, p = _green_pixels(block, used, grid, cell)
    if d.size < 100:
        return None
    n = block.shape[1]
    half = max(0.5 * (n - 1), 1.0)
    t = (x - half) / half
    b = x // _BIN
    u = x - (b * _BIN + 0.5 * (_BIN - 1))
    n_bins = int(b.max()) + 1
    base = centre[x]
    read = read_noise**2 / gain**2 + 1.0 / 12.0
    w = 1.0 / (np.maximum(d, 0.0) / gain + read)

    def model(theta):
        c = base + theta[0] + theta[1] * t + theta[2] * t * t
        g = np.exp(-0.5 * ((r - c) / np.exp(theta[3])) ** 2 + theta[4] * p)
        return _bin_fit(d, g, w, u, b, n_bins)

    def residual(theta):
        return np.sqrt(w) * (d - model(theta))

    theta = np.array([0.0, 0.0, 0.0, np.log(max(sigma, 0.3)), 0.0])
    lower = [-1.5, -1.5, -1.5, np.log(0.2), -1.0]
    upper = [1.5, 1.5, 1.5, np.log(3.0), 1.0]
    for _ in range(2):  # the second pass with the model's own variances
        fit = least_squares(residual, theta, bounds=(lower, upper), x_scale=0.05,
                            xtol=1e-10, ftol=1e-10)
        if not fit.success or not np.all(np.isfinite(fit.x)):
            return None
        theta = fit.x
        w = 1.0 / (np.maximum(model(theta), 0.0) / gain + read)
    cols = (np.arange(n) - half) / half
    shift = theta[0] + theta[1] * cols + theta[2] * cols**2
    return NarrowProfile(centre=centre + shift, sigma=float(np.exp(theta[3])),
                         centre_shift=float(np.max(np.abs(shift))))
