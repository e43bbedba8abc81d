# The extraction before it was split into stages (0fca7c7), kept to test the stages
# give the same numbers bit for bit; removed once they do.
"""Extraction of colour samples from a raw Bayer frame, every sample at its true position.

For each position x along the dispersion and each of the two colour rows of the
mosaic there (even and odd cross-dispersion index), the summed counts over the
trace, the number of pixels used and the share of the cross-dispersion profile
they hold. A column of an RGGB mosaic holds red and green in one column and green
and blue in the next: these samples keep their own x, and the forward model fits
them there - they are never merged into 2x2 super-pixels.

The steps, each in a module of its own: the window (fixed rows, a trace given, or a
trace found: `specutils_colorcal.extract.window`, `specutils_colorcal.extract.trace`);
the pixels excluded (NaN/inf, saturated or above the linearity limit, masked); the
per-colour background from sidebands (`specutils_colorcal.extract.background`); the
local profile, outlier rejection and the pixels whose noise the ADC clips
(`specutils_colorcal.extract.profile`); and the sums with each slot's profile share.
Every excluded pixel is counted by its reason.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from specutils_colorcal._utils.header import keyword
from specutils_colorcal._utils.validation import positive_float, positive_int
from specutils_colorcal._utils.warn import warn
from specutils_colorcal.bayer.pattern import cell_labels, resolve_pattern, validate_pattern
from specutils_colorcal.exceptions import FrameError
from specutils_colorcal.fit.samples import Samples
from specutils_colorcal.extract.background import sideband_background
from specutils_colorcal.extract.floor import adc_floor
from specutils_colorcal.extract.profile import (clipping_bias, parity_rows, reject_outliers,
                                                slot_fractions, slot_weights)
from specutils_colorcal.extract.trace import (TraceFit, centroid_drift, find_trace_in_rows,
                                              profile_width, refine_trace)
from specutils_colorcal.extract.window import window_rows

__all__ = ["pattern_cell", "ExtractedColors", "extract_colors", "LABELS", "BACKGROUNDS"]

LABELS = ("R", "G1", "G2", "B")

BackgroundMethod = Literal["auto", "sidebands", "none"]
BACKGROUNDS: tuple[str, ...] = ("auto", "sidebands", "none")

#: Fraction of a frame's pixels at the ADC floor above which clipping is handled.
CLIP_FRACTION = 1e-3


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
        Pixels excluded in the trace: ``{"masked": .., "saturated": .., "nonfinite": ..,
        "rejected": ..}`` (rejected: outliers such as cosmic rays and hot pixels).
    window : str
        Description of the cross-dispersion window used.
    extra_var : numpy.ndarray, shape (2, n)
        Variance (frame units²) the background adds to each sample: its photon noise
        and the uncertainty of its estimate.
    background : dict
        ``method`` ("sidebands" or "none") and ``level``: the median background per
        pixel of each colour (frame units).
    trace_center : numpy.ndarray or None
        The trace centre (rows) at every column, when the window followed a trace.
    clipped_fraction : float
        Fraction of the frame's usable pixels at the ADC's floor (its lowest value).
    pattern_source : str
        Where ``pattern`` came from (``BAYERPAT`` or the caller), for messages.
    background_modes : numpy.ndarray or None, shape (m, 2, n)
        The background estimate's uncertainty in the samples, as independent unit modes
        (`~specutils_colorcal.extract.background.Background.slot_modes`; frame units).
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
    extra_var: np.ndarray | None = None
    background: dict = dataclasses.field(default_factory=lambda: {"method": "none"})
    trace_center: np.ndarray | None = None
    clipped_fraction: float = 0.0
    pattern_source: str = ""
    background_modes: np.ndarray | None = None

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
        if self.extra_var is not None:
            read_var = read_var + self.extra_var
        group = np.array([[0], [1]]) * np.ones_like(self.label)
        return Samples(x=self.x, counts=self.counts, read_var=read_var, weight=self.weight,
                       color_index=self.label.copy(), group=group, gain=gain, colors=colors,
                       channels=LABELS, offset_modes=self.background_modes,
                       n_groups=2, n_pixels=self.n_pixels, masked_fraction=self.masked_fraction,
                       meta={"pattern": self.pattern, "window": self.window,
                             "gain": float(gain), "read_noise": float(read_noise),
                             "background": dict(self.background)})

    def with_pattern(self, pattern: str) -> "ExtractedColors":
        """These samples with the colours of another CFA ``pattern`` (of ``data[0, 0]``).

        The pixels summed do not depend on the pattern, only the colour each sum is
        given: trying the four patterns on one extraction costs no new extraction. The
        background levels move with their pixels.

        Examples
        --------
        >>> from specutils_colorcal import SensorResponse
        >>> from specutils_colorcal.simulate import linear_reference, simulate_bayer_frame
        >>> from specutils_colorcal.extract import extract_colors
        >>> sim = simulate_bayer_frame(SensorResponse.builtin("kai11002-like"),
        ...                            linear_reference(100), seed=1)
        >>> ex = extract_colors(sim.ccd, rows=sim.trace_rows).with_pattern("BGGR")
        >>> ex.pattern, ex.sample_labels()[:2]
        ('BGGR', ['B/G1', 'G2/R'])
        """
        old = pattern_cell(self.pattern, self.dispersion_axis)
        new = pattern_cell(pattern, self.dispersion_axis)
        cols = np.arange(self.label.shape[1])
        label = np.stack([new[0, cols % 2], new[1, cols % 2]])
        rename = {LABELS[int(a)]: LABELS[int(b)] for a, b in zip(old.ravel(), new.ravel())}
        background = dict(self.background)
        for key in ("level", "sigma"):
            if isinstance(background.get(key), dict):
                background[key] = {rename.get(k, k): v for k, v in background[key].items()}
        return dataclasses.replace(self, label=label, pattern=validate_pattern(pattern),
                                   background=background,
                                   pattern_source=f"the pattern tried is {pattern}")

    def sample_labels(self) -> list[str]:
        """The colours of each column's two samples, e.g. ``"R/G1"``."""
        pairs = np.array([f"{a}/{b}" for a in LABELS for b in LABELS])
        return pairs[len(LABELS) * self.label[0] + self.label[1]].tolist()


def pattern_cell(pattern: str, dispersion_axis: int = 1) -> np.ndarray:
    """Index into `LABELS` of the 2x2 cell's colours, ``[row parity, column parity]``,
    with the dispersion along axis 1 (the cell transposed for ``dispersion_axis=0``)."""
    names = cell_labels(validate_pattern(pattern))
    cell = np.array([[LABELS.index(str(names[r, c])) for c in range(2)] for r in range(2)])
    return cell.T if dispersion_axis == 0 else cell


def _pattern_and_data(ccd, pattern, dispersion_axis):
    if dispersion_axis not in (0, 1):
        raise ValueError(f"dispersion_axis must be 0 or 1, got {dispersion_axis!r}")
    meta = getattr(ccd, "meta", {}) or {}
    data = np.asarray(ccd.data)
    if data.ndim != 2:
        raise FrameError(f"expected a 2-D raw mosaic, got an array of shape {data.shape}")
    if data.dtype.kind not in "fiu":
        raise FrameError(f"frame data of type {data.dtype} cannot be calibrated; "
                         "it must be real numbers")
    if pattern is None:
        if meta.get("BAYERPAT") is None:
            raise FrameError("the frame has no BAYERPAT keyword; give the CFA pattern "
                             "(pattern='RGGB', or --pattern)")
        # BAYERPAT with the Bayer offsets and ROWORDER applied: the pattern of data[0, 0]
        pattern = validate_pattern(resolve_pattern(meta, shape=data.shape, as_stored=True))
        declared = str(meta["BAYERPAT"]).strip().upper()
        source = f"BAYERPAT says {declared}" + (
            "" if declared == pattern else
            f" ({pattern} at data[0, 0] with the Bayer offsets and ROWORDER)")
    else:
        pattern = validate_pattern(pattern)
        source = f"the pattern given is {pattern}"
    cell = pattern_cell(pattern, dispersion_axis)
    mask = getattr(ccd, "mask", None)
    if mask is not None and np.shape(mask) != data.shape:
        raise FrameError(f"the frame's mask has shape {np.shape(mask)} but its data "
                         f"{data.shape}; give a mask of the frame's shape")
    data = np.asarray(data, dtype=float)
    if dispersion_axis == 0:
        data = data.T
        mask = None if mask is None else np.asarray(mask).T
    return (meta, pattern, source, cell, data,
            None if mask is None else np.asarray(mask, bool))


def _find_window(data, bad, rows, trace, trace_width):
    """(window rows, trace centre or None, profile sigma, description)."""
    n_cross, n_disp = data.shape
    found = trace if isinstance(trace, TraceFit) else None
    if rows is None and trace is None:
        good = ~bad
        low = float(np.min(data, where=good, initial=np.inf))
        if n_cross < 16 or not np.isfinite(low) or \
                float(np.max(data, where=good, initial=-np.inf)) == low:
            idx, _, window = window_rows(n_cross, n_disp, rows=slice(None))
            return idx, None, None, window
        try:  # a few rows at a time: no copy of the whole frame
            found = find_trace_in_rows(lambda a, b: np.where(bad[a:b], np.nan, data[a:b]),
                                       data.shape)
        except FrameError as exc:
            warn(f"{exc}; all {n_cross} rows were used, which adds their noise and any "
                 "background")
            idx, _, window = window_rows(n_cross, n_disp, rows=slice(None))
            return idx, None, None, window + " (no trace found)"
    if found is not None:
        half = (positive_int(trace_width, "trace_width") // 2 if trace_width is not None
                else int(np.ceil(4.0 * found.sigma)) + 1)
        lo, hi = np.rint(found.centre).min() - half, np.rint(found.centre).max() + half
        if lo < 0 or hi >= n_cross:  # the trace fills the frame: use every row
            idx, _, window = window_rows(n_cross, n_disp, rows=slice(None))
            return idx, None, found.sigma, window + " (the trace fills the frame)"
        idx, centre, window = window_rows(n_cross, n_disp, trace=found.centre, half=half)
        return idx, centre, found.sigma, window.replace("trace", "trace found")
    if trace is not None:
        width = 32 if trace_width is None else trace_width
        idx, centre, window = window_rows(n_cross, n_disp, trace=trace,
                                          half=positive_int(width, "trace_width") // 2)
        return idx, centre, None, window
    idx, centre, window = window_rows(n_cross, n_disp, rows=rows)
    return idx, centre, None, window


def _background_sigma(variance, used, parity, cols, cell) -> dict:
    """RMS uncertainty (per pixel) of the background estimate under the trace, per colour."""
    out = {}
    by_row = parity.strides[1] == 0 and parity_rows(parity[:, 0])  # (slices: no copies)
    for p in (0, 1):
        # the rows of parity p: the same pixels, in order
        rows = by_row[p] if by_row else np.any(parity == p, axis=1)
        for q in (0, 1):
            sel = used[rows][:, q::2] & (parity[rows][:, q::2] == p)
            out[LABELS[int(cell[p, q])]] = \
                float(np.sqrt(np.mean(variance[rows][:, q::2][sel]))) if sel.any() else 0.0
    return out


def _sideband_geometry(idx, n_cross, sigma, gap, width):
    """(gap, width) of the sidebands: clear of the trace's wings, as wide as there is room."""
    if gap is None:
        half = 0.5 * (idx.max(axis=0) - idx.min(axis=0)).min()
        wing = 6.0 * sigma if sigma is not None and np.isfinite(sigma) else half + 3
        gap = int(max(3, np.ceil(wing - half)))
    if width is None:  # the room on the roomier side, where the trace leaves the most
        lower = idx.min(axis=0) - gap
        upper = n_cross - 1 - idx.max(axis=0) - gap
        room = max(float(np.median(lower)), float(np.median(upper)))
        width = int(np.clip(room, 4, 256))
    return int(gap), int(width)


def _fixed_window_centre(block, bad, idx, data, data_bad, saturation=None):
    """The profile's centre (rows) per column inside a fixed window, and its width.

    The centre from the window's own pixels (refined per bin of columns when the window
    is contiguous and wide enough); the width from the whole frame about it, so that a
    window cutting the profile's tails does not shrink it (saturated pixels left out).
    """
    rows = idx[:, 0]
    start = _global_centre(block, bad)
    centre = np.full(block.shape[1], rows[0] + start)
    sigma = _width_about(data, data_bad, centre, saturation)
    if np.isfinite(sigma) and np.all(np.diff(rows) == 1) and block.shape[0] >= 8:
        refined = refine_trace(np.where(bad, np.nan, block), centre - rows[0],
                               max(sigma, 0.5), n_bins=8)
        centre = rows[0] + refined
    return centre, sigma


def _width_about(data, bad, centre, saturation=None) -> float:
    """`profile_width` about ``centre`` from the rows it reaches (no full-frame copy)."""
    centre = np.asarray(centre, dtype=float)
    reach = int(min(40, data.shape[0] // 2 - 1))
    lo = max(int(np.floor(np.nanmin(centre))) - reach - 2, 0)
    hi = min(int(np.ceil(np.nanmax(centre))) + reach + 3, data.shape[0])
    near_bad = bad[lo:hi] if saturation is None else bad[lo:hi] | (data[lo:hi] >= saturation)
    near = np.where(near_bad, np.nan, data[lo:hi])
    return profile_width(near, centre - lo, reach=reach)


def _global_centre(block, bad) -> float:
    prof = np.sum(np.where(bad, 0.0, block), axis=1)
    if prof.size < 3:
        return 0.5 * (prof.size - 1)
    pair = 0.5 * (prof[:-1] + prof[1:])
    w = np.clip(pair - pair.min(), 0.0, None)
    return float(np.sum(w * (np.arange(pair.size) + 0.5)) / w.sum()) if w.sum() > 0 else \
        0.5 * (prof.size - 1)


def extract_colors(ccd, *, pattern: str | None = None, rows=None, trace=None,
                   trace_width: int | None = None, dispersion_axis: int = 1,
                   saturation: float | None = None,
                   background: BackgroundMethod = "auto",
                   background_gap: int | None = None, background_width: int | None = None,
                   background_smooth: int = 512,
                   reject: bool = True, rejection_threshold: float = 5.0,
                   gain: float | None = None, read_noise: float | None = None,
                   window_drift_limit: float | None = 0.5) -> ExtractedColors:
    """Sum the colour samples of a raw Bayer frame along the dispersion.

    Parameters
    ----------
    ccd : `~astropy.nddata.CCDData`
        Raw mosaic (bias/dark subtracted and flat-fielded as wanted).
    pattern : str, optional
        CFA pattern of ``data[0, 0]``; default ``BAYERPAT`` with the Bayer offsets.
    rows : slice or array of int, optional
        Cross-dispersion indices of a fixed window (``slice(None)``: every row).
    trace : array-like or specreduce trace, optional
        Trace centre at every position along the dispersion (an array, a list,
        ``FlatTrace``, ``FitTrace``, ``ArrayTrace``, ...); the window follows it. A
        `~specutils_colorcal.extract.trace.TraceFit` (a trace found, e.g. by
        `~specutils_colorcal.extract.trace.find_trace_in_rows` in a frame read in parts)
        is taken as the trace found: the window as for one found here.
        With neither ``rows`` nor ``trace`` the trace is found (specreduce's
        ``FitTrace`` on the colour-neutral 2x2-cell sums, refined by centroids) and the
        window follows it.
    trace_width : int, optional
        Full width of a window around a trace (default 32 for a trace given; about
        8 profile widths for a trace found).
    dispersion_axis : int
        1: dispersion along ``data[row, x]``; 0: along ``data[x, column]``.
    saturation : float, optional
        Pixels at or above are excluded; default the lower of ``SATURATE`` and
        ``LINLIMIT`` (the linearity limit) when present.
    background : {"auto", "sidebands", "none"}
        Subtract the per-colour background measured in sidebands beyond the window
        (``auto``: when the frame has the rows for them).
    background_gap, background_width : int, optional
        Rows between the window and each sideband (default: so that the sidebands start
        6 profile widths from the trace, clear of its wings) and rows per sideband
        (default: as many as the frame has, up to 256).
    background_smooth : int
        Knot spacing (columns) of the background's spline along the dispersion.
    reject : bool
        Reject outliers (cosmic rays, hot pixels) against the local profile.
    rejection_threshold : float
        In sigma.
    gain, read_noise : float, optional
        Noise model of the rejection (e-/count, e-); default ``GAIN``/``RDNOISE``.
    window_drift_limit : float or None
        Warn when the profile's centre moves by more than this (pixels) across a fixed
        window (a tilted trace that the window does not follow); None: never.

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
    if background not in BACKGROUNDS:
        raise ValueError(f"background must be one of {BACKGROUNDS}, got {background!r}")
    threshold = positive_float(rejection_threshold, "rejection_threshold")
    meta, pattern, source, cell, data, mask = _pattern_and_data(ccd, pattern,
                                                                dispersion_axis)
    n_cross, n_disp = data.shape
    if saturation is None:
        limits = [float(v) for v in (keyword(meta, "SATURATE"), keyword(meta, "LINLIMIT"))
                  if v is not None]
        saturation = min(limits) if limits else None
    # Unusable pixels: of the whole frame when the trace is to be found, else of the rows
    # the window and its sidebands can reach (the rest of a large frame is never read).
    if rows is None and (trace is None or isinstance(trace, TraceFit)):
        region = slice(0, n_cross)
    else:
        near = window_rows(n_cross, n_disp, rows=rows, trace=trace,
                           half=positive_int(32 if trace_width is None else trace_width,
                                             "trace_width") // 2)[0]
        margin = 256 + (background_gap if background_gap is not None else 64) + 48
        region = slice(max(int(near.min()) - margin, 0),
                       min(int(near.max()) + margin + 1, n_cross))
    # Rows beyond the region: marked bad only where read (wide sidebands), the rest never
    # written (np.zeros leaves them to the system's zeroed pages: no cost but the rows').
    frame_bad = np.zeros(data.shape, bool)
    np.logical_not(np.isfinite(data[region], out=frame_bad[region]), out=frame_bad[region])
    if mask is not None:
        frame_bad[region] |= mask[region]
    trace_bad = frame_bad  # (and the saturated pixels: for the trace to be found)
    if saturation is not None and region.stop - region.start == n_cross:
        trace_bad = np.zeros(data.shape, bool)
        np.logical_or(frame_bad[region], data[region] >= saturation,  # NaN compares False
                      out=trace_bad[region])
    idx, centre, sigma, window = _find_window(data, trace_bad, rows, trace, trace_width)
    if centre is not None and sigma is None:  # a trace given: its width places the sidebands
        width = _width_about(data, frame_bad, centre)
        sigma = width if np.isfinite(width) else None
    offset = meta.get("CROPY0")
    if dispersion_axis == 1 and isinstance(offset, (int, np.integer)) and offset \
            and not isinstance(trace, TraceFit):
        # A frame read with rows= (read_bayer_frame): name the rows of the whole frame.
        window = f"rows {int(offset) + int(idx.min())}:{int(offset) + int(idx.max()) + 1}" \
            + ("" if centre is None else " (trace)")
    cols = np.arange(n_disp)
    # The window on a grid of whole rows: a window that follows a trace steps by whole
    # rows, and a profile in window coordinates would jump at every step.
    if idx.shape[1] == 1:
        grid = idx[:, 0]
        inside = np.ones((grid.size, n_disp), bool)
    else:
        grid = np.arange(idx.min(), idx.max() + 1)
        inside = (grid[:, None] >= idx[0][None, :]) & (grid[:, None] <= idx[-1][None, :])
    row_index = np.broadcast_to(grid[:, None], inside.shape)
    block = data[grid]
    blockmask = None if mask is None else mask[grid]
    finite = np.isfinite(block)
    bad = ~finite & inside
    n_nonfinite = int(bad.sum())
    n_saturated = 0
    if saturation is not None:
        sat = finite & inside & (block >= saturation)
        n_saturated = int(sat.sum())
        bad = bad | sat
    n_masked = 0
    if blockmask is not None:
        n_masked = int((blockmask & inside & ~bad).sum())
        bad = bad | (blockmask & inside)
    parity = np.broadcast_to(grid[:, None] % 2, inside.shape)  # (a parity per row)
    raw_block = block  # (a copy of the rows: the non-finite values zeroed in place)
    raw_block[~finite] = 0.0
    used = inside & ~bad
    # the ADC's floor, over the rows the window and its sidebands can use
    reach = int(idx.max() - idx.min()) + 2 * (256 + int(6 * (sigma or 0.0)) + 8)
    lo_row = max(int(idx.min()) - reach, 0, region.start)  # (beyond region: all bad)
    hi_row = max(min(int(idx.max()) + reach + 1, n_cross, region.stop), lo_row)
    floor, at_floor, step = adc_floor(data[lo_row:hi_row], frame_bad[lo_row:hi_row])
    clipping = CLIP_FRACTION < at_floor < 0.5  # a pile-up at the floor (a flat frame is not)
    g = float(gain if gain is not None else (keyword(meta, "GAIN") or 1.0))
    rn = float(read_noise if read_noise is not None else (keyword(meta, "RDNOISE") or 0.0))
    # background from sidebands, per colour
    back = None
    gap, width = background_gap, background_width
    if background != "none":
        gap, width = _sideband_geometry(idx, n_cross, sigma, gap, width)
        # the rows beyond the region that the sidebands reach: unusable
        frame_bad[max(int(idx.min()) - gap - width, 0):region.start] = True
        frame_bad[region.stop:max(int(idx.max()) + gap + width + 1, region.stop)] = True
        back = sideband_background(data, frame_bad, idx, cell,  # (non-finite: bad)
                                   rows=row_index, gap=gap, width=width,
                                   smooth=background_smooth,
                                   floor=floor if clipping else None, step=step,
                                   gain=g, read_noise=rn)
        if back is None and background == "sidebands":
            raise FrameError(f"no room for background sidebands: the window ({window}) "
                             f"leaves fewer than 4 rows beyond a {gap}-row gap "
                             f"on both sides of the {n_cross}-row frame; use a narrower "
                             "window or background='none' (--background none)")
    bg = np.zeros_like(raw_block) if back is None else back.per_pixel
    bg_var = np.zeros_like(raw_block) if back is None else back.variance
    work = np.subtract(raw_block, bg, out=raw_block)
    fractions = slot_fractions(work, bad, parity, inside=inside)
    n_rejected = 0
    if reject:
        # a pixel's noise holds the background's photon noise too (and its estimate's)
        noise = np.maximum(bg, 0.0)  # bg_var + max(bg, 0) / g, in one array
        noise /= g
        noise += bg_var
        excluded, n_rejected = reject_outliers(work, bad | ~inside, parity, fractions, gain=g,
                                               read_noise=rn,
                                               extra_var=noise,
                                               threshold=threshold)
        bad = excluded & inside
        if n_rejected:
            fractions = slot_fractions(work, bad, parity, inside=inside)
    if clipping:
        excess = np.where(inside & ~bad, clipping_bias(work, bad | ~inside, parity, fractions,
                                                       bg, floor=floor, gain=g,
                                                       read_noise=rn, step=step), 0.0)
        work = work - excess
        n_clipped = int(np.count_nonzero(excess > 0.01))
        warn(f"{at_floor:.2%} of the frame's pixels sit at the ADC's floor ({floor:g}): "
             "the camera's offset is too low and the noise is clipped; the clipped mean of "
             f"the {n_clipped} trace pixels ({n_clipped / inside.sum():.2%}) whose expected "
             "level lies near the floor and the background were corrected for it, which "
             "assumes the noise model (GAIN, RDNOISE) is right; raise the camera's offset "
             "(bias level)")
    if centre is None:
        centre, measured = _fixed_window_centre(work, bad, idx, data, frame_bad, saturation)
        sigma = measured if sigma is None else sigma
        drift = max(float(np.ptp(centre)), centroid_drift(work, bad))
        if window_drift_limit is not None and rows is not None and drift > window_drift_limit:
            warn(f"the trace moves by {drift:.2f} pixels across the fixed window {window}: "
                 "a tilted or curved trace that the window does not follow; give trace= "
                 "or leave out rows= (--rows) so that it is found and followed")
    elif sigma is None:
        sigma = _width_about(data, frame_bad, centre)
    sigma = float(sigma) if np.isfinite(sigma) else 0.0
    used = inside & ~bad
    good = np.where(used, work, 0.0)
    of = parity_rows(parity[:, 0])  # the rows of each colour row (a parity a row)
    counts = np.stack([np.sum(good[rows], axis=0) for rows in of])
    npix = np.stack([np.sum(used[rows], axis=0) for rows in of]).astype(float)
    rows_float = np.broadcast_to(grid[:, None].astype(float), inside.shape)  # (no copy)
    weight = slot_weights(fractions, bad, parity, rows_float, centre=centre,
                          sigma=sigma, inside=inside)
    counts = np.where(npix > 0, counts, np.nan)
    label = np.stack([cell[0, cols % 2], cell[1, cols % 2]])
    # the background's photon noise (its estimate's uncertainty, correlated along the
    # dispersion, is the calibrator's business: a background term with that prior)
    extra = np.stack([np.sum(np.where(used[rows], np.maximum(bg[rows], 0.0) / g, 0.0),
                             axis=0) for rows in of])
    modes = None if back is None else back.slot_modes(used, row_index)
    record = {"method": "none"} if back is None else {
        "method": "sidebands", "level": back.level, "sigma": _background_sigma(
            bg_var, used, parity, cols, cell), "sidebands": back.n_bands,
        "gap": int(gap), "width": int(width), "smooth": int(background_smooth)}
    return ExtractedColors(x=cols.astype(float), counts=counts, n_pixels=npix, weight=weight,
                           label=label, pattern=pattern, dispersion_axis=dispersion_axis,
                           n_dispersion=n_disp, profile_sigma=sigma,
                           n_excluded={"masked": n_masked, "saturated": n_saturated,
                                       "nonfinite": n_nonfinite, "rejected": n_rejected},
                           window=window, extra_var=extra, background=record,
                           trace_center=None if rows is not None else np.asarray(centre),
                           clipped_fraction=at_floor, pattern_source=source,
                           background_modes=modes)
