"""Extraction of colour samples from a raw Bayer frame, every sample at its true position.

For each position x along the dispersion and each of the two colour rows of the
mosaic there (even and odd cross-dispersion index), the summed counts over the
trace, the number of pixels used and the share of the cross-dispersion profile
they hold. A column of an RGGB mosaic holds red and green in one column and green
and blue in the next: these samples keep their own x, and the forward model fits
them there - they are never merged into 2x2 super-pixels.

Saturated (>= ``SATURATE``), NaN/inf and masked pixels are excluded and counted.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from .._validation import positive_int
from ..bayer.pattern import cell_labels, resolve_pattern, validate_pattern
from ..exceptions import FrameError
from ..fit.samples import Samples

__all__ = ["ExtractedColors", "extract_colors", "LABELS"]

LABELS = ("R", "G1", "G2", "B")


@dataclasses.dataclass(frozen=True)
class ExtractedColors:
    """Colour samples of one frame along the dispersion.

    Attributes
    ----------
    x : numpy.ndarray, shape (n,)
        Pixel index along the dispersion of each position (the raw frame's).
    counts : numpy.ndarray, shape (2, n)
        Summed counts (frame units) of the even (0) and odd (1) cross-dispersion
        rows of the trace at each position; NaN where no pixel was usable.
    n_pixels : numpy.ndarray, shape (2, n)
        Pixels summed.
    weight : numpy.ndarray, shape (2, n)
        Share of the slot's cross-dispersion profile held by the pixels used
        (1 when none was excluded).
    label : numpy.ndarray of int, shape (2, n)
        Index into `LABELS` ('R', 'G1', 'G2', 'B') of each sample's colour.
    pattern : str
        CFA pattern of the frame's ``data[0, 0]``.
    dispersion_axis : int
    n_dispersion : int
        Frame size along the dispersion.
    profile_sigma : float
        RMS width of the cross-dispersion profile (pixels), estimated from the data.
        For profiles wider than 2 pixels, ``weight`` also holds each colour row's share
        of a Gaussian of that width, so that a window cutting the profile's tails does
        not bias the colour ratio; narrower profiles need the row balance fitted.
    n_excluded : dict
        Pixels excluded in the trace: ``{"masked": .., "saturated": .., "nonfinite": ..}``.
    window : str
        Description of the cross-dispersion window used.
    """

    x: np.ndarray
    counts: np.ndarray
    n_pixels: np.ndarray
    weight: np.ndarray
    label: np.ndarray
    pattern: str
    dispersion_axis: int
    n_dispersion: int
    profile_sigma: float
    n_excluded: dict
    window: str

    @property
    def n_trace_pixels(self) -> int:
        """Pixels inside the trace window (used or excluded)."""
        return int(self.n_pixels.sum() + sum(self.n_excluded.values()))

    @property
    def masked_fraction(self) -> float:
        """Fraction of the trace's pixels that were excluded."""
        total = self.n_trace_pixels
        return float(sum(self.n_excluded.values()) / total) if total else 1.0

    def forward_data(self, sensor, *, gain: float, read_noise: float) -> Samples:
        """These samples prepared for the forward fit.

        Parameters
        ----------
        sensor : `~specutils_colorcal.SensorResponse`
            Maps the CFA letters to its columns (a single ``G`` serves both greens).
        gain : float
            Electrons per count.
        read_noise : float
            Read noise in electrons; with the ADC's rounding (1/12 count² per pixel) it
            gives each sample's additive variance.

        Returns
        -------
        `~specutils_colorcal.fit.samples.Samples`
            Channels ``R``, ``G1``, ``G2``, ``B`` (the sensor's ``G`` column serves both
            greens unless it has ``G1`` and ``G2``) and two gain groups: the even and odd
            cross-dispersion rows.
        """
        mapping = sensor.bayer_qe_colors()
        colors = tuple(mapping[label] for label in LABELS)
        read_var = self.n_pixels * (read_noise**2 / gain**2 + 1.0 / 12.0)
        group = np.array([[0], [1]]) * np.ones_like(self.label)
        return Samples(x=self.x, counts=self.counts, read_var=read_var, weight=self.weight,
                       color_index=self.label.copy(), group=group, gain=gain, colors=colors,
                       channels=LABELS,
                       n_groups=2, n_pixels=self.n_pixels, masked_fraction=self.masked_fraction,
                       meta={"pattern": self.pattern, "window": self.window,
                             "gain": float(gain), "read_noise": float(read_noise)})

    def sample_labels(self) -> list[str]:
        """The colours of each column's two samples, e.g. ``"R/G1"``."""
        names = np.array(LABELS)
        return [f"{a}/{b}" for a, b in zip(names[self.label[0]], names[self.label[1]])]


def _window_rows(n_cross: int, rows, trace, trace_width: int, n_disp: int):
    """(row index array of shape (h, n) or (h, 1), description)."""
    if rows is not None and trace is not None:
        raise TypeError("give rows= or trace=, not both")
    if trace is not None:
        centre = getattr(trace, "trace", trace)
        centre = np.ma.filled(np.ma.asarray(centre, dtype=float), np.nan)
        if centre.shape != (n_disp,):
            raise FrameError(f"the trace has {centre.size} positions; the frame has {n_disp} "
                             "along the dispersion axis")
        if not np.all(np.isfinite(centre)):
            raise FrameError("the trace has NaN or masked positions; fit it first (FitTrace)")
        half = positive_int(trace_width, "trace_width") // 2
        base = np.rint(centre).astype(int)
        idx = base[None, :] + np.arange(-half, half + 1)[:, None]
        if idx.min() < 0 or idx.max() >= n_cross:
            raise FrameError(f"the trace window (±{half} pixels) runs off the frame; "
                             "use a smaller trace_width")
        return idx, f"trace ±{half}"
    if rows is None:
        return np.arange(n_cross)[:, None], "all rows"
    if isinstance(rows, slice):
        idx = np.arange(n_cross)[rows]
    else:
        idx = np.asarray(rows)
        if idx.dtype.kind not in "iu":
            raise TypeError(f"rows must be a slice or integer indices, got {rows!r}")
    if idx.size < 2:
        raise FrameError(f"the rows {rows!r} select {idx.size} cross-dispersion pixel(s) of "
                         f"{n_cross}; at least 2 (one of each colour row) are needed")
    return idx[:, None], f"rows {int(idx.min())}:{int(idx.max()) + 1}"


def extract_colors(ccd, *, pattern: str | None = None, rows=None, trace=None,
                   trace_width: int = 32, dispersion_axis: int = 1,
                   saturation: float | None = None) -> ExtractedColors:
    """Sum the colour samples of a raw Bayer frame along the dispersion.

    Parameters
    ----------
    ccd : `~astropy.nddata.CCDData`
        Raw mosaic (bias/dark subtracted and flat-fielded as wanted).
    pattern : str, optional
        CFA pattern of ``data[0, 0]``; default ``ccd.meta["BAYERPAT"]``.
    rows : slice or array of int, optional
        Cross-dispersion indices of the trace (default: all).
    trace : specreduce trace or array, optional
        Trace centre at every position along the dispersion (``FlatTrace``,
        ``FitTrace``, ...); pixels within ``trace_width / 2`` of it are used.
    trace_width : int
        Full width of the window around ``trace``.
    dispersion_axis : int
        1: dispersion along ``data[row, x]``; 0: along ``data[x, column]``.
    saturation : float, optional
        Pixels at or above are excluded; default ``ccd.meta["SATURATE"]`` if present.

    Returns
    -------
    ExtractedColors

    Examples
    --------
    >>> from specutils_colorcal import SensorResponse
    >>> from specutils_colorcal.simulate import linear_reference, simulate_bayer_frame
    >>> from specutils_colorcal.extract import extract_colors, LABELS
    >>> sim = simulate_bayer_frame(SensorResponse.builtin("kai11002-like"),
    ...                            linear_reference(100), seed=1)
    >>> ex = extract_colors(sim.ccd, rows=sim.trace_rows)
    >>> [LABELS[i] for i in ex.label[:, 0]], [LABELS[i] for i in ex.label[:, 1]]
    (['R', 'G2'], ['G1', 'B'])
    """
    if dispersion_axis not in (0, 1):
        raise ValueError(f"dispersion_axis must be 0 or 1, got {dispersion_axis!r}")
    meta = getattr(ccd, "meta", {}) or {}
    data = np.asarray(ccd.data)
    if pattern is None:
        if meta.get("BAYERPAT") is None:
            raise FrameError("the frame has no BAYERPAT keyword; give the CFA pattern "
                             "(pattern='RGGB', or --pattern)")
        # BAYERPAT with the Bayer offsets and ROWORDER applied: the pattern of data[0, 0]
        pattern = resolve_pattern(meta, shape=data.shape, as_stored=True)
    pattern = validate_pattern(pattern)
    if data.ndim != 2:
        raise FrameError(f"expected a 2-D raw mosaic, got an array of shape {data.shape}")
    if data.dtype.kind not in "fiu":
        raise FrameError(f"frame data of type {data.dtype} cannot be calibrated; "
                         "it must be real numbers")
    mask = getattr(ccd, "mask", None)
    cell = np.zeros((2, 2), dtype=int)
    names = cell_labels(pattern)
    for r in range(2):
        for c in range(2):
            cell[r, c] = LABELS.index(str(names[r, c]))
    if dispersion_axis == 0:
        data = data.T
        mask = None if mask is None else np.asarray(mask).T
        cell = cell.T
    n_cross, n_disp = data.shape
    if saturation is None and meta.get("SATURATE") is not None:
        saturation = float(meta["SATURATE"])
    idx, window = _window_rows(n_cross, rows, trace, trace_width, n_disp)
    offset = meta.get("CROPY0")
    if dispersion_axis == 1 and isinstance(offset, (int, np.integer)) and offset:
        # A frame read with rows= (read_bayer_frame): name the rows of the whole frame.
        window = f"rows {int(offset) + int(idx.min())}:{int(offset) + int(idx.max()) + 1}"
        if trace is not None:
            window += " (trace)"
    cols = np.arange(n_disp)
    if idx.shape[1] == 1:
        block = np.asarray(data[idx[:, 0], :], dtype=float)
        blockmask = None if mask is None else np.asarray(mask[idx[:, 0], :], dtype=bool)
        row_index = np.broadcast_to(idx, block.shape)
    else:
        block = np.asarray(data[idx, cols[None, :]], dtype=float)
        blockmask = None if mask is None else np.asarray(mask[idx, cols[None, :]], dtype=bool)
        row_index = idx
    finite = np.isfinite(block)
    bad = ~finite
    n_nonfinite = int(bad.sum())
    n_saturated = 0
    if saturation is not None:
        sat = finite & (block >= saturation)
        n_saturated = int(sat.sum())
        bad = bad | sat
    n_masked = 0
    if blockmask is not None:
        n_masked = int((blockmask & ~bad).sum())
        bad = bad | blockmask
    parity = row_index % 2
    good = np.where(bad, 0.0, block)
    counts = np.empty((2, n_disp))
    npix = np.empty((2, n_disp))
    total_pix = np.empty((2, n_disp))
    for s in (0, 1):
        in_s = parity == s
        counts[s] = np.sum(np.where(in_s, good, 0.0), axis=0)
        npix[s] = np.sum(in_s & ~bad, axis=0)
        total_pix[s] = np.sum(np.broadcast_to(in_s, block.shape), axis=0)
    weight = np.ones((2, n_disp))
    if bad.any():
        weight = _profile_weights(good, bad, parity, counts)
    counts = np.where(npix > 0, counts, np.nan)
    label = np.stack([cell[0, cols % 2], cell[1, cols % 2]])
    centre, sigma = _profile_moments(np.where(bad, np.nan, block))
    if sigma >= 2.0:
        # A window that cuts the profile's tails cuts the two colour rows unequally;
        # their share of a Gaussian of the measured centre and width corrects that.
        offsets = (row_index - row_index[:1]).astype(float)
        share = np.exp(-0.5 * ((offsets - centre) / sigma) ** 2)
        slot_share = np.stack([np.sum(np.where(parity == s, share, 0.0), axis=0)
                               for s in (0, 1)])
        weight = weight * slot_share / slot_share.mean(axis=0, keepdims=True)
    return ExtractedColors(x=cols.astype(float), counts=counts, n_pixels=npix, weight=weight,
                           label=label, pattern=pattern, dispersion_axis=dispersion_axis,
                           n_dispersion=n_disp, profile_sigma=sigma,
                           n_excluded={"masked": n_masked, "saturated": n_saturated,
                                       "nonfinite": n_nonfinite},
                           window=window)


def _profile_weights(good, bad, parity, counts):
    """Share of each slot's profile held by its usable pixels, from the data's own
    colour-normalised cross-dispersion profile."""
    slot_sum = np.where(parity == 0, counts[0][None, :], counts[1][None, :])
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(bad | (slot_sum <= 0), np.nan, good / slot_sum)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        prof = np.nanmedian(share, axis=1)
    prof = np.where(np.isfinite(prof), np.maximum(prof, 0.0), 0.0)
    weight = np.empty_like(counts)
    for s in (0, 1):
        in_s = parity == s
        full = np.sum(np.where(in_s, prof[:, None], 0.0), axis=0)
        kept = np.sum(np.where(in_s & ~bad, prof[:, None], 0.0), axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            weight[s] = np.where(full > 0, kept / full, 0.0)
    return weight


def _profile_moments(block) -> tuple[float, float]:
    """Centre (window offset) and RMS width of the cross-dispersion profile, with the
    colour modulation between alternate rows averaged out (pairwise sums)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        prof = np.nansum(block, axis=1)
    if prof.size < 3:
        return 0.0, 0.0
    smooth = 0.5 * (prof[:-1] + prof[1:])
    pos = np.arange(smooth.size) + 0.5
    w = np.clip(smooth - np.min(smooth), 0.0, None)
    if w.sum() <= 0:
        return 0.0, 0.0
    mean = np.sum(w * pos) / w.sum()
    var = np.sum(w * (pos - mean) ** 2) / w.sum() - 0.25  # pairwise smoothing adds 1/4
    return float(mean), float(np.sqrt(max(var, 0.0)))
