"""Extraction of colour samples from a raw Bayer frame, every sample at its true position.

For each position x along the dispersion and each of the two colour rows of the
mosaic there (even and odd cross-dispersion index), the summed counts over the
trace, the number of pixels used and the share of the cross-dispersion profile
they hold. A column of an RGGB mosaic holds red and green in one column and green
and blue in the next: these samples keep their own x, and the forward model fits
them there - they are never merged into 2x2 super-pixels.

`extract_colors` runs the stages of `specutils_colorcal.extract.stages` in turn: the
usable region (NaN/inf, saturated or above the linearity limit, masked pixels); the
window (fixed rows, a trace given, or a trace found: `specutils_colorcal.extract.window`,
`specutils_colorcal.extract.trace`); the per-colour background from sidebands
(`specutils_colorcal.extract.background`); outlier rejection and the pixels whose noise
the ADC clips (`specutils_colorcal.extract.profile`); the profile's centre; and the sums
with each slot's profile share. Every excluded pixel is counted by its reason. How it
extracts is an `~specutils_colorcal.extract.ExtractionOptions`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .._utils.deprecation import deprecated_keywords
from .._utils.header import keyword
from ..bayer.pattern import cell_labels, validate_pattern
from ..fit.samples import Samples
from .options import ExtractionOptions
from .stages import (adc_clipping, background_record, centring, colour_sums,
                     compact_sources, find_window, frame_data, linear_level, narrow_profile,
                     reject_and_correct, saturation_level, subtract_sidebands, usable_region,
                     window_block)

__all__ = ["pattern_cell", "ExtractedColors", "extract_colors", "extraction_options",
           "LABELS"]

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
        not bias the colour ratio; narrower profiles need the row balance fitted, and
        one that crosses the rows (a tilted trace) has ``weight`` and ``trace_center``
        from its profile fitted per colour row (`specutils_colorcal.extract.narrow`).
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
    compact_sources : tuple of `~specutils_colorcal.extract.compact.CompactSource`
        Compact sources found and masked (the zero-order image of a slitless spectrum;
        their pixels counted as ``masked``), in the frame's rows and columns along the
        dispersion.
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
    compact_sources: tuple = ()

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
                             "background": dict(self.background),
                             **({"masked_sources": [c.as_dict() for c in
                                                    self.compact_sources]}
                                if self.compact_sources else {})})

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


_DEPRECATED = {name: f"extract_colors(ccd, ExtractionOptions({name}=...))"
               for name in ("background", "background_gap", "background_width",
                            "background_smooth", "reject", "rejection_threshold",
                            "window_drift_limit")}


def extraction_options(options, deprecated=None, *, function="extract_colors",
                       **window) -> ExtractionOptions:
    """The `ExtractionOptions` of a call: ``options`` (default ones when None), the
    deprecated per-field keywords applied, then the window of the call (`with_window`)."""
    if options is None:
        options = ExtractionOptions()
    elif not isinstance(options, ExtractionOptions):
        raise TypeError(f"options must be ExtractionOptions, got {type(options).__name__}")
    if deprecated:
        options = options.replace(**deprecated_keywords(function, deprecated, _DEPRECATED))
    return options.with_window(**window)


def extract_colors(ccd, options: ExtractionOptions | None = None, *,
                   pattern: str | None = None, rows=None, trace=None,
                   trace_width: int | None = None, dispersion_axis: int | None = None,
                   saturation: float | None = None, linear_fraction: float | None = None,
                   gain: float | None = None, read_noise: float | None = None,
                   **deprecated) -> ExtractedColors:
    """Sum the colour samples of a raw Bayer frame along the dispersion.

    Parameters
    ----------
    ccd : `~astropy.nddata.CCDData`
        Raw mosaic (bias/dark subtracted and flat-fielded as wanted).
    options : `~specutils_colorcal.extract.ExtractionOptions`, optional
        How to extract (the window, the background sidebands, the outlier rejection);
        default ``ExtractionOptions()``.
    pattern, rows, trace, trace_width, dispersion_axis : optional
        The window of this frame, replacing the options' own when given (see
        `~specutils_colorcal.extract.ExtractionOptions`): the CFA pattern of
        ``data[0, 0]`` (default ``BAYERPAT`` with the Bayer offsets), fixed rows, or a
        trace to follow (with neither the trace is found: specreduce's ``FitTrace`` on
        the colour-neutral 2x2-cell sums, refined by centroids), the window's width,
        the dispersion axis.
    saturation : float, optional
        Pixels at or above are excluded; default the lower of ``SATURATE`` and
        ``LINLIMIT`` (the linearity limit) when present.
    linear_fraction : float, optional
        The pixels whose level (the median of their colour's 9 along the row) is at or
        above this fraction of the saturation are excluded too, counted as saturated;
        default 1 with ``LINLIMIT`` (the declared limit is the level), else 0.95
        (``stages.LINEAR_FRACTION``: where real sensors stop being linear). A frame
        linear to the top declares ``LINLIMIT = SATURATE`` (or give 1).
    gain, read_noise : float, optional
        Noise model of the rejection (e-/count, e-); default ``GAIN``/``RDNOISE``.
    **deprecated
        ``background``, ``background_gap``, ``background_width``, ``background_smooth``,
        ``reject``, ``rejection_threshold``, ``window_drift_limit``: the keywords of
        0.1, now fields of ``options`` (a `DeprecationWarning`).

    Returns
    -------
    ExtractedColors

    Examples
    --------
    >>> from specutils_colorcal import SensorResponse
    >>> from specutils_colorcal.simulate import linear_reference, simulate_bayer_frame
    >>> from specutils_colorcal.extract import ExtractionOptions, LABELS, extract_colors
    >>> sim = simulate_bayer_frame(SensorResponse.builtin("kai11002-like"),
    ...                            linear_reference(100), seed=1)
    >>> ex = extract_colors(sim.ccd, rows=sim.trace_rows)
    >>> [LABELS[i] for i in ex.label[:, 0]], [LABELS[i] for i in ex.label[:, 1]]
    (['R', 'G2'], ['G1', 'B'])
    >>> plain = extract_colors(sim.ccd, ExtractionOptions(background="none", reject=False),
    ...                        rows=sim.trace_rows)
    >>> plain.background, plain.n_excluded["rejected"]
    ({'method': 'none'}, 0)
    """
    options = extraction_options(options, deprecated, pattern=pattern, rows=rows, trace=trace,
                                 trace_width=trace_width, dispersion_axis=dispersion_axis)
    if options.pattern == "auto":
        raise ValueError("pattern='auto' is the calibrator's (it tries the four patterns "
                         "on one extraction); give the CFA pattern or None (BAYERPAT)")
    axis = options.dispersion_axis
    meta, pattern, source, data, mask = frame_data(ccd, options.pattern, axis)
    cell = pattern_cell(pattern, axis)
    n_disp = data.shape[1]
    saturation = saturation_level(meta, saturation)
    region, frame_bad, trace_bad = usable_region(data, mask, options, saturation)
    sources, mask = compact_sources(data, frame_bad, trace_bad, mask, region,
                                    options.source_masking)
    idx, centre, sigma, window = find_window(data, trace_bad, frame_bad, meta, options)
    g = float(gain if gain is not None else (keyword(meta, "GAIN") or 1.0))
    rn = float(read_noise if read_noise is not None else (keyword(meta, "RDNOISE") or 0.0))
    block = window_block(data, mask, idx, saturation,
                         linear_level(meta, saturation, linear_fraction), gain=g,
                         read_noise=rn)
    clip = adc_clipping(data, frame_bad, region, idx, sigma)
    back, bg, bg_var, gap, width = subtract_sidebands(
        data, frame_bad, region, block, cell, options, sigma=sigma, window=window, clip=clip,
        gain=g, read_noise=rn)
    fractions = reject_and_correct(block, bg, bg_var, options, clip=clip, gain=g,
                                   read_noise=rn)
    centre, sigma = centring(block, data, frame_bad, options, centre=centre, sigma=sigma,
                             saturation=saturation, window=window)
    centre, sigma, sampled = narrow_profile(block, cell, centre=centre, sigma=sigma, gain=g,
                                            read_noise=rn)
    counts, npix, weight, extra = colour_sums(block, fractions, bg, centre=centre,
                                              sigma=sigma, gain=g, sampled=sampled)
    record, modes = background_record(back, block, bg_var, cell, LABELS, gap=gap,
                                      width=width, smooth=options.background_smooth)
    cols = np.arange(n_disp)
    label = np.stack([cell[0, cols % 2], cell[1, cols % 2]])
    return ExtractedColors(x=cols.astype(float), counts=counts, n_pixels=npix, weight=weight,
                           label=label, pattern=pattern, dispersion_axis=axis,
                           n_dispersion=n_disp, profile_sigma=sigma,
                           n_excluded=dict(block.excluded), window=window, extra_var=extra,
                           background=record,
                           trace_center=None if options.rows is not None
                           else np.asarray(centre),
                           clipped_fraction=clip[1], pattern_source=source,
                           background_modes=modes, compact_sources=sources)
