"""Checks of a calibration's inputs and results, and the warnings they give.

* `line_fraction` - does the lamp look like a line source (fluorescent, arc)?
* `quality_warnings` - the warnings every calibration path gives from its quality
  numbers (poor fit, line lamp, many pixels excluded);
* `reference_reversed` - do the colours say the wavelength runs the other way?
* `constrained_range_warning` - does the calibration reach beyond where arc lines
  constrained the sensor file's characterisation?
* `second_order_warning` - can the grating's second order put light on the detector?
"""

from __future__ import annotations

import numpy as np

import threading

from .._utils.warn import warn, warn_now
from ..exceptions import UncharacterisedSensorWarning
from ..fit.misfit import CHI2_LIMIT, chi2_limit
from ..fit.models import model_wavelengths
from ..sensor.position import GEOMETRY_KEY, MOVED_TOLERANCE, moved_columns

__all__ = ["ABSOLUTE_ACCURACY_NOTE", "warn_uncharacterised",
           "line_fraction", "LINE_FRACTION_LIMIT", "column_line_fraction",
           "quality_warnings", "reference_reversed", "constrained_range_warning",
           "second_order_reach", "second_order_span", "second_order_warning",
           "moved_spectrum_warning"]

#: `line_fraction` above which a lamp is reported as a line source.
LINE_FRACTION_LIMIT = 0.01

#: What a built-in (uncharacterised) curve means for absolute wavelengths, measured:
#: raw frames simulated with one laboratory's curves of a camera model, calibrated with
#: the built-in curve of the same model (4008 columns, 4700-7000 Å, 3200 K lamp).
ABSOLUTE_ACCURACY_NOTE = (
    "its curve was measured on another unit of the camera model, and two units (or two "
    "laboratories) differ: absolute wavelengths can be off by 10-14 Å rms (up to 26-43 Å; "
    "zero point off by hundreds of km/s) with an error bar that does not know it "
    "(rv_accuracy stays unknown). Differential results (relative_to, drift) are not "
    "affected. For absolute wavelengths, measure your own unit once: colorcal "
    "characterize (docs: 'Characterise your camera')")

_WARNED: set[str] = set()
_WARNED_LOCK = threading.Lock()


def warn_uncharacterised(sensor) -> bool:
    """Warn once per process and sensor that a built-in ``sensor`` is not the user's unit.

    An `UncharacterisedSensorWarning` (text: `ABSOLUTE_ACCURACY_NOTE`) when ``sensor`` is
    a built-in curve without 1-sigma errors (`SensorResponse.characterised
    <specutils_colorcal.sensor.SensorResponse.characterised>` is False: every built-in),
    the first time it is seen in the process; True when it warned. A user's file without
    errors is not warned about (its ``rv_accuracy`` is unknown all the same).

    Examples
    --------
    >>> import warnings
    >>> from specutils_colorcal import SensorResponse
    >>> from specutils_colorcal.calibrate.diagnostics import warn_uncharacterised
    >>> sensor = SensorResponse.builtin("canon-eos-600d")
    >>> with warnings.catch_warnings(record=True):
    ...     warnings.simplefilter("always")
    ...     warned = [warn_uncharacterised(sensor) for _ in range(3)]
    >>> warned[1:]          # at most the first call warns (none if one did before)
    [False, False]
    """
    from ..sensor import SensorResponse

    if getattr(sensor, "characterised", True) or sensor.name not in SensorResponse.builtin_names():
        return False
    key = sensor.name
    with _WARNED_LOCK:
        if key in _WARNED:
            return False
        _WARNED.add(key)
    # a note on the session, not on one fit: issued now, never in a fit's quality
    warn_now(f"sensor {sensor.name!r} is not characterised: {ABSOLUTE_ACCURACY_NOTE}",
             UncharacterisedSensorWarning)
    return True


def line_fraction(flux, sigma=None) -> float:
    """Fraction of positions whose flux is a narrow peak above the continuum.

    ``flux`` is the flux at each position along the dispersion (the forward model's
    profiled flux, `~specutils_colorcal.fit.result.FitResult.flux`), ``sigma`` its
    1-sigma error at each position if known. Its continuum is a running median over 1/20
    of the positions (at least 9); a position counts as a line when its flux exceeds
    twice that continuum *and* the continuum by more than 5 times the local noise: the
    robust standard deviation of the flux about the continuum over the same running
    window (1.4826 times the running median of the absolute deviations; at least that
    of all positions, astropy's ``mad_std``), or ``sigma`` where that is larger. A
    smooth continuum -- a blackbody, a halogen lamp, vignetting, a white LED, even a
    sharp step (the median keeps edges) -- scores ~0 however noisy
    (where the flux is faint, its noise is large and so is the local cut); a fluorescent
    or arc lamp, whose light is concentrated in emission lines on a weak continuum,
    scores the fraction of positions in its lines (a few per cent or more). NaN for
    fewer than 9 usable positions.

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.calibrate.diagnostics import line_fraction
    >>> x = np.arange(1000.)
    >>> line_fraction(1000 + x)
    0.0
    >>> lines = 10 + 1000 * np.exp(-0.5 * ((x[:, None] - [200, 500, 800]) / 3) ** 2).sum(1)
    >>> 0.01 < line_fraction(lines) < 0.1
    True
    >>> faint = np.random.default_rng(1).normal(np.where(x < 500, 1e4, 50.0), 40.0)
    >>> line_fraction(faint)  # a faint half with noise of its own size: no lines
    0.0
    """
    from astropy.stats import mad_std
    from scipy.ndimage import median_filter

    values = np.asarray(flux, dtype=float).ravel()
    usable = np.isfinite(values)
    errors = None
    if sigma is not None:
        errors = np.asarray(sigma, dtype=float).ravel()
        if errors.shape != values.shape:
            raise ValueError(f"sigma has {errors.size} values, flux {values.size}; give "
                             "one error per position")
        usable &= np.isfinite(errors)
        errors = errors[usable]
    values = values[usable]
    if values.size < 9:
        return float("nan")
    size = max(9, (values.size // 20) | 1)
    base = median_filter(values, size=size, mode="nearest")
    excess = values - base
    noise = 1.4826 * median_filter(np.abs(excess), size=size, mode="nearest")
    # never below the robust noise of all positions (the running one can reach 0 at the
    # ends, where the median's padding repeats the end value)
    noise = np.maximum(noise, float(mad_std(excess)))
    if errors is not None:
        noise = np.maximum(noise, errors)
    return float(np.mean(excess > np.maximum(base, 5.0 * noise)))


def column_line_fraction(counts) -> float:
    """`line_fraction` of the raw column sums of a mosaic's samples, per column parity.

    Neighbouring columns of a mosaic hold different colours (red and green, then green
    and blue), so their sums alternate in level; each parity alone follows the lamp.
    """
    counts = np.asarray(counts, dtype=float)
    total = np.nansum(counts, axis=0)
    usable = np.isfinite(counts).all(axis=0)
    parts = [line_fraction(total[p::2][usable[p::2]]) for p in (0, 1)]
    return float(np.nanmean(parts)) if np.any(np.isfinite(parts)) else float("nan")


def moved_spectrum_warning(sensor, model, n_pixels: int) -> None:
    """Warn when a frame's spectrum sits elsewhere on the chip than where ``sensor`` was
    characterised and the file carries no position term.

    A table from one arc + continuum pair holds each curve as the columns where that
    pair put each wavelength saw it; behind a fast lens the curves shift across the
    chip, and a frame with the spectrum moved along it is then biased by the part of the
    shift common to the curves, which no fit of the frame can see
    (`specutils_colorcal.sensor.position`). Only a frame with as many columns as the
    characterisation's is checked (the same chip: another spectrograph or camera is
    another light path, whose term no file from this one describes); files without the
    characterisation's geometry (built-in curves) are not.
    """
    if sensor.position is not None:
        return
    seen = (sensor.meta or {}).get(GEOMETRY_KEY)
    if not hasattr(seen, "get") or seen.get("n_pixels") != int(n_pixels):
        return
    lam = model_wavelengths(model, np.arange(int(n_pixels), dtype=float))
    moved = moved_columns(sensor, lam)
    if moved is None or moved <= MOVED_TOLERANCE * int(n_pixels):
        return
    warn(f"this frame has its wavelengths up to {moved:.0f} columns from where {sensor.label} "
         "was characterised (the spectrum moved along the chip) "
         "and the file has no position term: if the colour response shifts across the "
         "chip (chief-ray angle behind a fast lens) the solution is biased by the shift's "
         "common part, which no fit of this frame can see; measure it (colorcal "
         "characterize --position-pair) or calibrate with the spectrum where it was "
         "characterised")


def quality_warnings(quality: dict) -> None:
    """The warnings of a fit's quality numbers (one place for every calibration path).

    * reduced chi-square above `chi2_limit` of the fit's degrees of freedom
      (``quality["dof"]``, else `CHI2_LIMIT`): the model does not fit. For
      ``method="forward"`` the samples against the forward model; for ``method="paper"``
      the 2x2 cells' colour fractions against the fitted λ(x), the cell approximation's
      own residual removed (`~specutils_colorcal.paper.estimator.fit_paper_cells`);
    * `line_fraction` above `LINE_FRACTION_LIMIT`: a line lamp, not a continuum;
    * more than 20 % of the trace pixels excluded.
    """
    dof = quality.get("dof")
    limit = CHI2_LIMIT if dof is None else chi2_limit(dof)
    method = quality.get("method")
    if method in ("forward", "paper") and quality["reduced_chi2"] > limit:
        what = ("the colour-fraction model" if method == "forward" else
                "the paper method's cell model (the sensor's colour fractions at the fitted "
                "solution, one wavelength per 2x2 cell)")
        warn(f"{what} fits the data poorly (reduced chi-square "
             f"{quality['reduced_chi2']:.3g}, above {limit:.3g} for {dof} degrees of "
             "freedom): likely a background or offset left in the frame (bias, dark, "
             "scattered light: background='auto', --background, --bias, --dark), "
             "crosstalk or a sensor file that does not match this camera, defects not "
             "masked (--mask), an uncorrected flat (--flat), or a lamp that is not a "
             "smooth continuum; the uncertainties are unreliable")
    fraction = quality.get("line_fraction")
    if fraction is not None and fraction > LINE_FRACTION_LIMIT:
        warn(f"the lamp looks like a line source (fluorescent or arc), not a continuum: "
             f"line_fraction = {fraction:.3g} of the positions are narrow flux peaks above "
             f"the continuum (limit {LINE_FRACTION_LIMIT:g}); the solution is unreliable "
             "where the light is in lines - use an incandescent or halogen lamp")
    if quality.get("masked_fraction", 0.0) > 0.2:
        warn(f"{quality['masked_fraction']:.0%} of the trace pixels were "
             "excluded (saturated, NaN or masked)")


def reference_reversed(samples, sensor, reference_wavelength) -> bool:
    """Whether the colour ratios match the mirrored reference far better than it.

    Parameters
    ----------
    samples : `~specutils_colorcal.fit.samples.Samples`
        At least two sample slots per column.
    sensor : `~specutils_colorcal.SensorResponse`
    reference_wavelength : numpy.ndarray
        Reference λ at every pixel along the dispersion (Å).
    """
    lam_ref = np.asarray(reference_wavelength, dtype=float)
    x = samples.x.astype(int)
    ok = np.isfinite(samples.counts).all(axis=0) & (samples.weight > 0).all(axis=0)
    if ok.sum() < 10:
        return False
    c = samples.counts[:, ok]
    with np.errstate(invalid="ignore", divide="ignore"):
        observed = c[0] / (c[0] + c[1])
    cols = np.arange(int(ok.sum()))

    def misfit(lam):
        qe, _ = sensor.evaluate_angstrom(lam[x[ok]], samples.colors)
        q0 = qe[samples.color_index[0, ok], cols] * samples.weight[0, ok]
        q1 = qe[samples.color_index[1, ok], cols] * samples.weight[1, ok]
        with np.errstate(invalid="ignore", divide="ignore"):
            return float(np.nanmedian(np.abs(observed - q0 / (q0 + q1))))

    direct, mirrored = misfit(lam_ref), misfit(lam_ref[::-1])
    return bool(np.isfinite(direct) and np.isfinite(mirrored) and mirrored < 0.25 * direct)


def constrained_range_warning(sensor, lo: float, hi: float) -> None:
    """Warn when the reference range ``lo``-``hi`` (Å) runs beyond the span where arc
    lines constrained the sensor's characterisation (its meta ``constrained_range``).

    There the file's wavelength scale was extrapolated from the lines: its curves are
    known (with their errors), their wavelengths less well. Sensors without the key
    (built-in curves, files made elsewhere) give no warning.

    Examples
    --------
    >>> import warnings
    >>> import astropy.units as u
    >>> from specutils_colorcal import SensorResponse
    >>> s = SensorResponse([500, 550, 600, 650] * u.nm, {"G": [.2, .4, .2, .1],
    ...                    "R": [.1, .2, .4, .5]},
    ...                    meta={"constrained_range": ["5200 Angstrom", "6300 Angstrom"]})
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     constrained_range_warning(s, 5000.0, 6300.0)
    >>> print(caught[0].message)  # doctest: +ELLIPSIS
    the reference range 5000.0-6300.0 Angstrom runs beyond ... 5000.0-5200.0 Angstrom ...
    """
    span = sensor.constrained_range
    if span is None:
        return
    c_lo, c_hi = (float(v) for v in span.to_value("Angstrom"))
    lo, hi = min(lo, hi), max(lo, hi)
    parts = ((lo, min(hi, c_lo)), (max(lo, c_hi), hi))
    outside = [f"{a:.1f}-{b:.1f} Angstrom" for a, b in parts if b > a + 0.05]
    if outside:
        warn(f"the reference range {lo:.1f}-{hi:.1f} Angstrom runs beyond the span where arc "
             f"lines constrained the sensor's characterisation ({c_lo:.1f}-{c_hi:.1f} "
             f"Angstrom, {sensor.label}): {' and '.join(outside)} rest(s) on an extrapolated "
             "wavelength scale, which its errors may not cover; characterise with a lamp "
             "whose lines reach there (e.g. --arc HG.fits --lines mercury for the blue)")


def second_order_reach(sensor, hi: float, cut_on: float = 0.0) -> float | None:
    """The shortest first-order wavelength (Å) where second-order light reaches the
    pixels - twice the sensor table's blue limit or the order-blocking filter's cut-on
    ``cut_on`` (Å), whichever is redder - or None when the reference's red end ``hi``
    (Å) does not pass it by more than 1 Å (a reference that ends on it has none)."""
    limit = max(float(sensor.wavelength_range[0].to_value("Angstrom")), float(cut_on))
    return 2.0 * limit if hi > 2.0 * limit + 1.0 else None


def second_order_span(sensor, lo: float, hi: float, *, cut_on: float = 0.0,
                      fitted: bool = False) -> tuple[float, float] | None:
    """(first, last): the first-order wavelengths (Å) of the reference ``lo``-``hi``
    that the grating's second order can reach (light of half of them), or None: when
    the range stays short of twice the sensor's blue limit, an order-blocking filter of
    cut-on ``cut_on`` (Å) keeps it off, or the second order is ``fitted``."""
    lo, hi = min(lo, hi), max(lo, hi)
    start = second_order_reach(sensor, hi, cut_on)
    if start is None or fitted:
        return None
    return max(lo, start), hi


_SECOND_ORDER_WARNED: set = set()


def second_order_warning(sensor, lo: float, hi: float, *, cut_on: float = 0.0,
                         fitted: bool = False, once: bool = True) -> bool:
    """Warn when the reference range ``lo``-``hi`` (Å) reaches twice the sensor's blue
    limit, so that the grating's second order can bring light of λ/2 onto the detector;
    True when it can (`second_order_span`).

    The warning is about the set-up, not a frame: it is issued once per process for
    each sensor, range and filter (``once``; every call with ``once=False``), at once,
    never into a fit's ``quality["warnings"]`` (a solution says it in
    ``quality["second_order_light"]``). Silent when an order-blocking filter of cut-on
    ``cut_on`` (Å; the sensor file's ``order_blocking_filter`` or the lamp's) keeps it
    off, or when the second order is ``fitted`` (``FitOptions(nuisances=("order2",))``).

    Examples
    --------
    >>> import warnings
    >>> from specutils_colorcal import SensorResponse
    >>> s = SensorResponse.builtin("kai11002-like")
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     second_order_warning(s, 5000.0, 9400.0, once=False)
    True
    >>> print(caught[0].message)  # doctest: +ELLIPSIS
    the reference range 5000.0-9400.0 Angstrom reaches twice the sensor's blue limit, ...
    >>> second_order_warning(s, 5000.0, 9400.0, cut_on=4950.0)
    False
    """
    lo, hi = min(lo, hi), max(lo, hi)
    span = second_order_span(sensor, lo, hi, cut_on=cut_on, fitted=fitted)
    if span is None:
        return False
    first = span[0]
    start = second_order_reach(sensor, hi, cut_on)
    what = (f"the cut-on of the order-blocking filter, {start / 2:.1f} Angstrom"
            if cut_on > float(sensor.wavelength_range[0].to_value("Angstrom"))
            else f"the sensor's blue limit, {start / 2:.1f} Angstrom in {sensor.label}")
    message = (
        f"the reference range {lo:.1f}-{hi:.1f} Angstrom reaches twice {what}: at "
        f"{first:.1f}-{hi:.1f} Angstrom the grating's second order can bring light of "
        f"{first / 2:.1f}-{hi / 2:.1f} Angstrom onto the detector, which biases the "
        "solution (about -2 sigma at 1 % second-order efficiency, docs: 'Accuracy and "
        "systematics'); put an order-blocking filter with a cut-on above "
        f"{hi / 2:.0f} Angstrom in the light path and declare it (sensor file meta "
        "order_blocking_filter, or ContinuumLamp(order_filter=...)), or fit it: "
        "FitOptions(nuisances=(\"order2\",))")
    if once:
        with _WARNED_LOCK:
            if message in _SECOND_ORDER_WARNED:
                return True
            _SECOND_ORDER_WARNED.add(message)
    warn_now(message)  # (about the set-up: not into the quality of whichever fit is first)
    return True
