"""The stages of `~specutils_colorcal.extract.extract_colors`, in the order it runs them.

1. `frame_data` - the frame as float rows along the dispersion, its pattern and mask;
2. `usable_region` - the unusable pixels (NaN/inf, masked, saturated) of the rows the
   extraction can reach, and `compact_sources`: a zero-order image found and masked
   (`specutils_colorcal.extract.compact`; more than `MAX_COMPACT_SOURCES` are a line
   lamp's emission lines, left alone);
3. `find_window` and `window_block` - the cross-dispersion window (fixed rows, a trace
   given, a trace found) and its pixels on a grid of whole rows, each excluded pixel
   counted by its reason;
4. `subtract_sidebands` - the per-colour background from sidebands beyond the window
   (`specutils_colorcal.extract.background`);
5. `reject_and_correct` - outlier rejection against the local profile and the
   correction of the pixels whose noise the ADC clips
   (`specutils_colorcal.extract.profile`);
6. `centring` - the profile's centre and width, and `narrow_profile`: a narrow trace
   that crosses the rows has its profile modelled per colour row
   (`specutils_colorcal.extract.narrow`);
7. `colour_sums` - the sums of each colour row with each slot's profile share.

Each stage takes the `~specutils_colorcal.extract.options.ExtractionOptions` it needs;
the geometry (window half-widths, sideband gaps and widths, the rows reached) is the
options' own.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .._utils.header import keyword
from .._utils.validation import positive_float
from .._utils.warn import warn
from ..bayer.pattern import resolve_pattern, validate_pattern
from ..exceptions import FrameError
from .background import Background, sideband_background
from .compact import compact_mask, find_compact_sources
from .floor import adc_floor, noise_is_cut
from .narrow import fit_narrow_profile
from .options import ExtractionOptions
from .profile import clipping_bias, parity_rows, reject_outliers, slot_fractions, slot_weights
from .trace import TraceFit, centroid_drift, find_trace_in_rows, profile_width, refine_trace
from .window import window_rows

__all__ = ["frame_data", "saturation_level", "linear_level", "above_linear", "usable_region",
           "compact_sources", "find_window", "WindowBlock", "window_block",
           "subtract_sidebands", "reject_and_correct", "centring", "narrow_profile",
           "colour_sums", "CLIP_FRACTION", "MAX_COMPACT_SOURCES", "FORCED_COMPACT_SOURCES",
           "LINEAR_FRACTION"]

#: Without a linearity limit declared (``LINLIMIT``), the pixels whose level is at or above
#: this fraction of the saturation are excluded like saturated ones: real sensors
#: compress a few per cent below what a header calls saturation (a response with its
#: knee 5 % below ``SATURATE`` biased the zero point by -1.5 sigma; docs: "Benchmarks").
LINEAR_FRACTION = 0.95

#: Compact sources masked at most: a star's zero order (and a neighbour's); more are the
#: emission lines of a line lamp along the trace, which are not masked.
MAX_COMPACT_SOURCES = 2
#: Compact sources masked at most when asked to mask every one (``reject`` naming
#: ``"all-sources"``: a crowded slitless field).
FORCED_COMPACT_SOURCES = 32

#: Fraction of a frame's pixels at the ADC floor above which clipping is handled.
CLIP_FRACTION = 1e-3


# ---------------------------------------------------------------------- 1. the frame
def frame_data(ccd, pattern, dispersion_axis):
    """(meta, pattern, where it came from, data as float with the dispersion along
    axis 1, mask or None) of a raw frame; ``pattern`` None: the frame's ``BAYERPAT``."""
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
    mask = getattr(ccd, "mask", None)
    if mask is not None and np.shape(mask) != data.shape:
        raise FrameError(f"the frame's mask has shape {np.shape(mask)} but its data "
                         f"{data.shape}; give a mask of the frame's shape")
    data = np.asarray(data, dtype=float)
    if dispersion_axis == 0:
        data = data.T
        mask = None if mask is None else np.asarray(mask).T
    return meta, pattern, source, data, None if mask is None else np.asarray(mask, bool)


def saturation_level(meta, saturation):
    """The saturation given, else the lower of ``SATURATE`` and ``LINLIMIT`` (or None)."""
    if saturation is not None:
        return saturation
    limits = [float(v) for v in (keyword(meta, "SATURATE"), keyword(meta, "LINLIMIT"))
              if v is not None]
    return min(limits) if limits else None


def linear_level(meta, saturation, linear_fraction: float | None = None):
    """The level from which the response is taken as non-linear: ``linear_fraction`` of
    the saturation (default `LINEAR_FRACTION`, or 1 with a linearity limit declared as
    ``LINLIMIT``: the saturation level then is that limit, applied to the counts); None
    for a fraction of 1 or no saturation known."""
    if linear_fraction is None:
        linear_fraction = 1.0 if keyword(meta, "LINLIMIT") is not None else LINEAR_FRACTION
    fraction = positive_float(linear_fraction, "linear_fraction")
    if fraction > 1.0:
        raise ValueError(f"linear_fraction must be a fraction of the saturation in (0, 1] "
                         f"(e.g. 0.9), got {linear_fraction!r}")
    if saturation is None or fraction == 1.0:
        return None
    return fraction * float(saturation)


def above_linear(block, finite, linear: float, gain: float, read_noise: float) -> np.ndarray:
    """The pixels of ``block`` (whole frame rows) where the response is above its linear
    part: where the level about them - the median of the 9 pixels of their colour along
    their row, centred on them - is at or above ``linear``, or where their own counts
    are 5 sigma above it (a sharp feature). Deciding by the level about a pixel rather
    than by its own counts leaves the pixels kept free of a cut through their noise (a
    pixel kept because its noise took it below the cut would be biased low)."""
    from scipy.ndimage import median_filter

    values = np.where(finite, block, 0.0)
    level = np.empty_like(values)
    for p in (0, 1):
        level[:, p::2] = median_filter(values[:, p::2], size=(1, 9), mode="nearest")
    sigma = np.sqrt(linear / gain + (read_noise / gain) ** 2)
    return finite & ((level >= linear) | (block >= linear + 5.0 * sigma))


# ---------------------------------------------------------------------- 2. usable region
def usable_region(data, mask, options: ExtractionOptions, saturation):
    """(region, bad pixels of the frame, bad pixels for the trace search).

    The region is the rows whose pixels are checked: the whole frame when the trace is
    to be found, else the rows the window and its sidebands can reach
    (`ExtractionOptions.region_margin`; the rest of a large frame is never read).
    """
    n_cross, n_disp = data.shape
    rows, trace = options.rows, options.trace
    if rows is None and (trace is None or isinstance(trace, TraceFit)):
        region = slice(0, n_cross)
    else:
        near = window_rows(n_cross, n_disp, rows=rows, trace=trace,
                           half=options.given_trace_half())[0]
        margin = options.region_margin()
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
    return region, frame_bad, trace_bad


def compact_sources(data, frame_bad, trace_bad, mask, region, masking: str = "auto"):
    """(the compact sources found, the mask with them): a zero-order image masked in
    ``frame_bad`` and ``trace_bad`` (in place) and in the frame's mask (a new array).
    ``masking`` (`ExtractionOptions.source_masking`): ``"auto"`` - at most
    `MAX_COMPACT_SOURCES`; ``"force"`` - up to `FORCED_COMPACT_SOURCES`; ``"off"`` -
    none."""
    if masking == "off":
        return (), mask
    most = FORCED_COMPACT_SOURCES if masking == "force" else MAX_COMPACT_SOURCES
    found = find_compact_sources(data[region], frame_bad[region], max_sources=most + 1)
    if masking == "force":
        found = found[:most]
    if not found or len(found) > most:
        # (more: the emission lines of a line lamp, the line-source check's business)
        return (), mask
    found = tuple(dataclasses.replace(s, row=s.row + region.start) for s in found)
    where = compact_mask(data.shape, found)
    frame_bad |= where
    if trace_bad is not frame_bad:
        trace_bad |= where
    return found, where if mask is None else mask | where


# ---------------------------------------------------------------------- 3. the window
def find_window(data, bad, frame_bad, meta, options: ExtractionOptions):
    """(window rows, trace centre or None, profile sigma or None, description).

    Fixed rows, a trace given, or - with neither - the trace found and followed; a
    trace given has its width measured (it places the sidebands).
    """
    idx, centre, sigma, window = _window_of(data, bad, options)
    if centre is not None and sigma is None:  # a trace given: its width places the sidebands
        width = width_about(data, frame_bad, centre)
        sigma = width if np.isfinite(width) else None
    offset = meta.get("CROPY0")
    if options.dispersion_axis == 1 and isinstance(offset, (int, np.integer)) and offset \
            and not isinstance(options.trace, TraceFit):
        # A frame read with rows= (read_bayer_frame): name the rows of the whole frame.
        window = f"rows {int(offset) + int(idx.min())}:{int(offset) + int(idx.max()) + 1}" \
            + ("" if centre is None else " (trace)")
    return idx, centre, sigma, window


def _window_of(data, bad, options: ExtractionOptions):
    n_cross, n_disp = data.shape
    rows, trace = options.rows, options.trace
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
        half = options.found_trace_half(found.sigma)
        lo, hi = np.rint(found.centre).min() - half, np.rint(found.centre).max() + half
        if lo < 0 or hi >= n_cross:  # the trace fills the frame: use every row
            idx, _, window = window_rows(n_cross, n_disp, rows=slice(None))
            return idx, None, found.sigma, window + " (the trace fills the frame)"
        idx, centre, window = window_rows(n_cross, n_disp, trace=found.centre, half=half)
        return idx, centre, found.sigma, window.replace("trace", "trace found")
    if trace is not None:
        idx, centre, window = window_rows(n_cross, n_disp, trace=trace,
                                          half=options.given_trace_half())
        return idx, centre, None, window
    idx, centre, window = window_rows(n_cross, n_disp, rows=rows)
    return idx, centre, None, window


@dataclasses.dataclass
class WindowBlock:
    """The window's pixels on a grid of whole rows (a window that follows a trace steps
    by whole rows, and a profile in window coordinates would jump at every step).

    ``work`` holds the counts being worked on (the background subtracted, clipping
    corrected, in place); ``bad`` the pixels excluded inside the window.
    """

    idx: np.ndarray
    grid: np.ndarray
    inside: np.ndarray
    row_index: np.ndarray
    parity: np.ndarray
    work: np.ndarray
    bad: np.ndarray
    excluded: dict


def window_block(data, mask, idx, saturation, linear=None, *, gain: float = 1.0,
                 read_noise: float = 0.0) -> WindowBlock:
    """The `WindowBlock` of window ``idx``, its unusable pixels counted by reason (those
    at or above ``saturation``, or above the ``linear`` level: `above_linear`, counted as
    saturated)."""
    n_disp = data.shape[1]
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
        if linear is not None and linear < saturation and \
                np.max(block, where=finite & inside, initial=-np.inf) >= linear:
            sat |= inside & above_linear(block, finite, linear, gain, read_noise)
        n_saturated = int(sat.sum())
        bad = bad | sat
    n_masked = 0
    if blockmask is not None:
        n_masked = int((blockmask & inside & ~bad).sum())
        bad = bad | (blockmask & inside)
    parity = np.broadcast_to(grid[:, None] % 2, inside.shape)  # (a parity per row)
    block[~finite] = 0.0  # (a copy of the rows: the non-finite values zeroed in place)
    return WindowBlock(idx=idx, grid=grid, inside=inside, row_index=row_index, parity=parity,
                       work=block, bad=bad,
                       excluded={"masked": n_masked, "saturated": n_saturated,
                                 "nonfinite": n_nonfinite, "rejected": 0})


def adc_clipping(data, frame_bad, region, idx, sigma):
    """(floor, fraction of pixels at it, ADC step, whether the noise is clipped), over
    the rows the window and its sidebands can use.

    The noise is clipped when the floor holds more than `CLIP_FRACTION` of the pixels
    (less than half: a flat frame is not clipped) and its pixels are scattered like
    clipped noise (`~specutils_colorcal.extract.floor.noise_is_cut`): the runs of exact
    zeros off the trace of a noise-free or very low-noise frame are not clipping."""
    n_cross = data.shape[0]
    reach = ExtractionOptions.floor_reach(int(idx.max() - idx.min()), sigma)
    lo_row = max(int(idx.min()) - reach, 0, region.start)  # (beyond region: all bad)
    hi_row = max(min(int(idx.max()) + reach + 1, n_cross, region.stop), lo_row)
    floor, at_floor, step = adc_floor(data[lo_row:hi_row], frame_bad[lo_row:hi_row])
    clipping = (CLIP_FRACTION < at_floor < 0.5  # a pile-up at the floor (a flat frame is not)
                and noise_is_cut(data[lo_row:hi_row], frame_bad[lo_row:hi_row], floor))
    return floor, at_floor, step, clipping


# ---------------------------------------------------------------------- 4. sidebands
def subtract_sidebands(data, frame_bad, region, block: WindowBlock, cell, options, *,
                       sigma, window, clip, gain, read_noise):
    """The background from sidebands (None without), subtracted from ``block.work`` in
    place; (background, per-pixel background, its variance, gap, width).

    ``clip`` is `adc_clipping`'s result; the rows beyond ``region`` that the sidebands
    reach are marked bad in ``frame_bad``.
    """
    floor, _, step, clipping = clip
    n_cross = data.shape[0]
    idx = block.idx
    back = None
    gap, width = options.background_gap, options.background_width
    if options.background != "none":
        gap, width = options.sideband_geometry(idx, n_cross, sigma)
        # the rows beyond the region that the sidebands reach: unusable
        frame_bad[max(int(idx.min()) - gap - width, 0):region.start] = True
        frame_bad[region.stop:max(int(idx.max()) + gap + width + 1, region.stop)] = True
        back = sideband_background(data, frame_bad, idx, cell,  # (non-finite: bad)
                                   rows=block.row_index, gap=gap, width=width,
                                   smooth=options.background_smooth,
                                   floor=floor if clipping else None, step=step,
                                   gain=gain, read_noise=read_noise)
        if back is None and options.background == "sidebands":
            raise FrameError(f"no room for background sidebands: the window ({window}) "
                             f"leaves fewer than 4 rows beyond a {gap}-row gap "
                             f"on both sides of the {n_cross}-row frame; use a narrower "
                             "window or background='none' (--background none)")
    bg = np.zeros_like(block.work) if back is None else back.per_pixel
    bg_var = np.zeros_like(block.work) if back is None else back.variance
    block.work = np.subtract(block.work, bg, out=block.work)
    return back, bg, bg_var, gap, width


# ---------------------------------------------------------------------- 5. rejection
def reject_and_correct(block: WindowBlock, bg, bg_var, options: ExtractionOptions, *,
                       clip, gain, read_noise):
    """Outliers rejected against the local profile (``block.bad`` and the count
    updated) and the ADC's clipping corrected (``block.work``, with a warning); the
    slot fractions of the profile."""
    floor, at_floor, step, clipping = clip
    inside, parity = block.inside, block.parity
    work = block.work
    fractions = slot_fractions(work, block.bad, parity, inside=inside)
    if options.rejects_outliers:
        # a pixel's noise holds the background's photon noise too (and its estimate's)
        noise = np.maximum(bg, 0.0)  # bg_var + max(bg, 0) / g, in one array
        noise /= gain
        noise += bg_var
        excluded, n_rejected = reject_outliers(work, block.bad | ~inside, parity, fractions,
                                               gain=gain, read_noise=read_noise,
                                               extra_var=noise,
                                               threshold=options.rejection_threshold)
        block.bad = excluded & inside
        block.excluded["rejected"] = n_rejected
        if n_rejected:
            fractions = slot_fractions(work, block.bad, parity, inside=inside)
    if clipping:
        bad = block.bad
        excess = np.where(inside & ~bad, clipping_bias(work, bad | ~inside, parity, fractions,
                                                       bg, floor=floor, gain=gain,
                                                       read_noise=read_noise, step=step), 0.0)
        block.work = work - excess
        n_clipped = int(np.count_nonzero(excess > 0.01))
        warn(f"{at_floor:.2%} of the frame's pixels sit at the ADC's floor ({floor:g}): "
             "the camera's offset is too low and the noise is clipped; the clipped mean of "
             f"the {n_clipped} trace pixels ({n_clipped / inside.sum():.2%}) whose expected "
             "level lies near the floor and the background were corrected for it, which "
             "assumes the noise model (GAIN, RDNOISE) is right; raise the camera's offset "
             "(bias level)")
    return fractions


# ---------------------------------------------------------------------- 6. centring
def centring(block: WindowBlock, data, frame_bad, options: ExtractionOptions, *, centre,
             sigma, saturation, window):
    """(centre per column, profile sigma): of the trace followed, or measured inside a
    fixed window (with a warning when the trace moves across it)."""
    if centre is None:
        centre, measured = _fixed_window_centre(block.work, block.bad, block.idx, data,
                                                frame_bad, saturation)
        sigma = measured if sigma is None else sigma
        drift = max(float(np.ptp(centre)), centroid_drift(block.work, block.bad))
        limit = options.window_drift_limit
        if limit is not None and options.rows is not None and drift > limit:
            warn(f"the trace moves by {drift:.2f} pixels across the fixed window {window}: "
                 "a tilted or curved trace that the window does not follow; give trace= "
                 "or leave out rows= (--rows) so that it is found and followed")
    elif sigma is None:
        sigma = width_about(data, frame_bad, centre)
    return centre, float(sigma) if np.isfinite(sigma) else 0.0


def _fixed_window_centre(block, bad, idx, data, data_bad, saturation=None):
    """The profile's centre (rows) per column inside a fixed window, and its width.

    The centre from the window's own pixels (refined per bin of columns when the window
    is contiguous and wide enough); the width from the whole frame about it, so that a
    window cutting the profile's tails does not shrink it (saturated pixels left out).
    """
    rows = idx[:, 0]
    start = _global_centre(block, bad)
    centre = np.full(block.shape[1], rows[0] + start)
    sigma = width_about(data, data_bad, centre, saturation)
    if np.isfinite(sigma) and np.all(np.diff(rows) == 1) and block.shape[0] >= 8:
        refined = refine_trace(np.where(bad, np.nan, block), centre - rows[0],
                               max(sigma, 0.5), n_bins=8)
        centre = rows[0] + refined
    return centre, sigma


def width_about(data, bad, centre, saturation=None) -> float:
    """`~specutils_colorcal.extract.trace.profile_width` about ``centre`` from the rows it
    reaches (no full-frame copy)."""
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


def narrow_profile(block: WindowBlock, cell, *, centre, sigma, gain, read_noise):
    """(centre, sigma, whether the profile is modelled per colour row): a trace
    narrower than `~specutils_colorcal.extract.narrow.NARROW_SIGMA` that crosses the
    rows has its centre and width fitted on its green pixels
    (`~specutils_colorcal.extract.narrow.fit_narrow_profile`)."""
    fitted = fit_narrow_profile(block.work, block.inside & ~block.bad, block.grid, cell,
                                centre, sigma, gain=gain, read_noise=read_noise)
    if fitted is None:
        return centre, sigma, False
    return fitted.centre, fitted.sigma, True


# ---------------------------------------------------------------------- 7. the sums
def colour_sums(block: WindowBlock, fractions, bg, *, centre, sigma, gain,
                sampled: bool = False):
    """(counts, pixels summed, profile share, background photon variance) of the even
    (0) and odd (1) colour rows at every position, shape (2, n) each; ``sampled``: the
    shares of a narrow profile modelled per colour row (`narrow_profile`)."""
    inside, parity, bad = block.inside, block.parity, block.bad
    used = inside & ~bad
    good = np.where(used, block.work, 0.0)
    of = parity_rows(parity[:, 0])  # the rows of each colour row (a parity a row)
    counts = np.stack([np.sum(good[rows], axis=0) for rows in of])
    npix = np.stack([np.sum(used[rows], axis=0) for rows in of]).astype(float)
    rows_float = np.broadcast_to(block.grid[:, None].astype(float), inside.shape)  # (no copy)
    weight = slot_weights(fractions, bad, parity, rows_float, centre=centre,
                          sigma=sigma, inside=inside, sampled=sampled)
    counts = np.where(npix > 0, counts, np.nan)
    # the background's photon noise (its estimate's uncertainty, correlated along the
    # dispersion, is the calibrator's business: a background term with that prior)
    extra = np.stack([np.sum(np.where(used[rows], np.maximum(bg[rows], 0.0) / gain, 0.0),
                             axis=0) for rows in of])
    return counts, npix, weight, extra


def background_record(back: Background | None, block: WindowBlock, bg_var, cell, labels, *,
                      gap, width, smooth) -> tuple[dict, np.ndarray | None]:
    """(the ``background`` record of `ExtractedColors`, the estimate's modes or None)."""
    if back is None:
        return {"method": "none"}, None
    used = block.inside & ~block.bad
    modes = back.slot_modes(used, block.row_index)
    return {"method": "sidebands", "level": back.level,
            "sigma": _background_sigma(bg_var, used, block.parity, cell, labels),
            "sidebands": back.n_bands, "gap": int(gap), "width": int(width),
            "smooth": int(smooth)}, modes


def _background_sigma(variance, used, parity, cell, labels) -> dict:
    """RMS uncertainty (per pixel) of the background estimate under the trace, per colour."""
    out = {}
    by_row = parity.strides[1] == 0 and parity_rows(parity[:, 0])  # (slices: no copies)
    for p in (0, 1):
        # the rows of parity p: the same pixels, in order
        rows = by_row[p] if by_row else np.any(parity == p, axis=1)
        for q in (0, 1):
            sel = used[rows][:, q::2] & (parity[rows][:, q::2] == p)
            out[labels[int(cell[p, q])]] = \
                float(np.sqrt(np.mean(variance[rows][:, q::2][sel]))) if sel.any() else 0.0
    return out
