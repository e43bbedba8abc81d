"""Why a fit did not converge: the frame diagnosed before any advice is given.

A fit that ends at the edge of its search range is told to widen ``search_range``; that
is the right advice only when the reference is far off. Frames that cannot be fitted as
they are fail the same way, and widening the range does not help them
(`diagnose_failure` finds which, `diagnosed_error` rewrites the error):

* `narrow_tilted_trace` - a trace narrower than ~1 pixel whose centre crosses CFA rows
  along the frame: each colour row samples the profile at a changing height;
* `compact_sources` - a compact source on or beside the trace (the zero-order image of
  a slitless frame, a star), or narrow emission lines;
* `wrong_orientation` - the light runs along the other axis (a vertical dispersion
  fitted as horizontal);
* `no_background_room` - no background was subtracted: no room for sidebands beside
  the trace window, with scattered light or an offset left in the frame;
* `second_order` - the reference reaches twice the sensor's blue limit, where
  second-order light of the blue falls on the red.

Each returns a `Diagnosis` (the cause measured, the advice that fixes it) or None.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..exceptions import ConvergenceError

__all__ = ["Diagnosis", "diagnose_failure", "diagnosed_error", "narrow_tilted_trace",
           "compact_sources", "wrong_orientation", "no_background_room", "second_order",
           "NARROW_SIGMA"]

#: Profile sigma (pixels) below which a trace crossing CFA rows is too narrow to fit.
NARROW_SIGMA = 1.0

#: A compact source is brighter than the running median along the trace by this factor
#: (and by 10 robust standard deviations of the row).
_COMPACT_CONTRAST = 2.0


@dataclasses.dataclass(frozen=True)
class Diagnosis:
    """A cause of a failed fit: what was measured (``cause``) and what fixes it
    (``advice``)."""

    name: str
    cause: str
    advice: str

    def __str__(self) -> str:
        return f"{self.cause}: {self.advice}"


def narrow_tilted_trace(extracted) -> Diagnosis | None:
    """A trace narrower than `NARROW_SIGMA` whose centre moves by a row or more.

    Examples
    --------
    >>> import types
    >>> import numpy as np
    >>> from specutils_colorcal.calibrate.failure import narrow_tilted_trace
    >>> ex = types.SimpleNamespace(profile_sigma=0.6, n_dispersion=1500,
    ...                            trace_center=30 + 0.005 * np.arange(1500))
    >>> narrow_tilted_trace(ex).name
    'narrow tilted trace'
    """
    sigma = float(getattr(extracted, "profile_sigma", np.nan))
    centre = getattr(extracted, "trace_center", None)
    if centre is None or not np.isfinite(sigma) or sigma >= NARROW_SIGMA:
        return None
    centre = np.asarray(centre, dtype=float)
    centre = centre[np.isfinite(centre)]
    if centre.size < 2 or float(np.ptp(centre)) < 1.0:
        return None
    moved = float(np.ptp(centre))
    n = int(getattr(extracted, "n_dispersion", centre.size))
    tilt = float(np.degrees(np.arctan(moved / max(n - 1, 1))))
    limit = float(np.degrees(np.arctan(0.5 / max(n - 1, 1))))
    return Diagnosis(
        "narrow tilted trace",
        f"the trace is narrow (profile sigma {sigma:.2f} pixels, below {NARROW_SIGMA:g}) and "
        f"tilted by {tilt:.2f} deg: its centre crosses {moved:.1f} rows of the colour "
        "filter array along the frame, so each colour row samples the profile at a height "
        "that changes along the spectrum",
        f"rotate the camera so the spectrum runs along the rows (a tilt below {limit:.3f} "
        "deg keeps its centre within half a row), or widen the trace to a sigma of 1.5 "
        "pixels or more (defocus slightly, or open the slit); a wider search_range does "
        "not help")


def _rows_of(data, extracted):
    """The rows of ``data`` (dispersion along axis 1) around the trace window."""
    centre = getattr(extracted, "trace_center", None)
    sigma = float(getattr(extracted, "profile_sigma", np.nan))
    if centre is None or not np.isfinite(sigma):
        return slice(0, data.shape[0])
    reach = int(np.ceil(8 * max(sigma, 1.0))) + 8
    lo = max(int(np.floor(np.nanmin(centre))) - reach, 0)
    hi = min(int(np.ceil(np.nanmax(centre))) + reach + 1, data.shape[0])
    return slice(lo, hi)


def compact_sources(data, extracted=None) -> Diagnosis | None:
    """Compact sources on or beside the trace (``data``: dispersion along axis 1).

    The light is compared along each row with its running median over 31 pixels of the
    same colour: a compact source is a group of pixels brighter than twice that median
    and by 10 robust standard deviations of the row, of at least 12 pixels spanning at
    least 4 rows and 4 columns (cosmic rays and hot pixels are smaller: at most 7 pixels
    in 4 x 4 in the simulator's) and at most 40 columns (the continuum is longer). One
    to five: compact sources (a zero-order image, a star); more: emission lines.
    """
    from scipy import ndimage

    block = np.asarray(data, dtype=float)[_rows_of(data, extracted)]
    if block.shape[1] < 64 or block.shape[0] < 3:
        return None
    block = np.where(np.isfinite(block), block, np.nanmedian(block))
    base = np.empty_like(block)
    for p in (0, 1):  # each colour of a row alone (neighbouring columns differ)
        base[:, p::2] = ndimage.median_filter(block[:, p::2], size=(1, 31), mode="nearest")
    excess = block - base
    noise = 1.4826 * np.median(np.abs(excess), axis=1, keepdims=True)
    bright = (excess > 10.0 * np.maximum(noise, 1e-12)) & \
        (block > _COMPACT_CONTRAST * np.maximum(base, 0.0))
    labels, n = ndimage.label(bright, structure=np.ones((3, 3)))
    found = []
    for k, where in enumerate(ndimage.find_objects(labels), start=1):
        rows, cols = where
        n_rows, n_cols = rows.stop - rows.start, cols.stop - cols.start
        if n_rows >= 4 and 4 <= n_cols <= 40 and np.count_nonzero(labels[where] == k) >= 12:
            found.append((cols.start + cols.stop - 1) / 2)
    if not found:
        return None
    at = ", ".join(f"{c:.0f}" for c in sorted(found)[:5])
    if len(found) > 5:
        return Diagnosis(
            "emission lines",
            f"{len(found)} narrow bright patches lie along the trace (at columns {at}, ...): "
            "the light is in emission lines, not a continuum",
            "colour calibration needs a continuum lamp (halogen, incandescent, the sky); an "
            "arc frame is for 'colorcal characterize --arc'")
    return Diagnosis(
        "compact source",
        f"{len(found)} compact source(s) lie on or beside the trace at column(s) {at} along "
        "the dispersion, at least twice as bright as the spectrum there (a zero-order "
        "image of a slitless frame, a star or a reflection)",
        "mask it (a mask on the frame, CCDData.mask, or --mask) or crop the frame to the "
        "columns clear of it, then fit again")


def wrong_orientation(data, dispersion_axis: int = 1) -> Diagnosis | None:
    """The light extends along the axis taken as the cross-dispersion and is compact
    along the one taken as the dispersion: the spectrum runs the other way.

    ``data`` is the frame as given (not transposed). The light above the frame's median,
    summed along each axis, is measured by the fraction of the axis that holds 80 % of
    it: a spectrum covers much of its dispersion axis (half of it for a 3200 K lamp) and
    little of the other (an eighth for a trace of sigma 3 pixels in 64 rows). The
    orientation is wrong when that fraction is below a quarter along the assumed
    dispersion, and above 30 % and twice as large across it.
    """
    frame = np.asarray(data, dtype=float)
    if frame.ndim != 2 or min(frame.shape) < 8:
        return None
    light = np.clip(np.nan_to_num(frame - np.nanmedian(frame)), 0.0, None)
    if not light.sum() > 0:
        return None

    def spread(axis):  # fraction of the indices of ``axis`` holding 80 % of the light
        profile = np.sort(light.sum(axis=1 - axis))[::-1]
        cum = np.cumsum(profile) / profile.sum()
        return (int(np.searchsorted(cum, 0.8)) + 1) / profile.size

    along, across = spread(dispersion_axis), spread(1 - dispersion_axis)
    if not (along < 0.25 and across > 0.3 and across > 2 * along):
        return None
    other = 1 - dispersion_axis
    return Diagnosis(
        "orientation",
        f"the light covers {across:.0%} of axis {other} but only {along:.0%} of axis "
        f"{dispersion_axis}, the axis taken as the dispersion: the spectrum runs along "
        f"axis {other} (a {'vertical' if other == 0 else 'horizontal'} dispersion)",
        f"fit with dispersion_axis={other} (--dispersion-axis {other}), or rotate the "
        "frame")


def no_background_room(extracted, options, fit_options) -> Diagnosis | None:
    """No background subtracted (no sidebands, and no fitted offset)."""
    if fit_options.background_degree is not None or \
            getattr(extracted, "background", {}).get("method") != "none":
        return None
    return Diagnosis(
        "no background",
        f"No background was subtracted (background={options.background!r}; the frame has "
        "no room for sidebands beside the trace window, or they were turned off): a frame "
        "that still holds an offset (bias or dark not subtracted, scattered light) fails "
        "like this",
        "subtract them (--bias, --dark), give rows that leave sidebands, or fit the offset "
        "(FitOptions(background_degree=2), --background fit)")


def second_order(sensor, lo: float, hi: float) -> Diagnosis | None:
    """The reference (``lo``-``hi`` Å) reaches twice the sensor's blue limit (the
    shortest wavelength of its curves): second-order light can fall on the red part."""
    blue = float(np.min(sensor.wavelength.to_value("Angstrom")))
    lo, hi = min(lo, hi), max(lo, hi)
    if hi <= 2.0 * blue:
        return None
    return Diagnosis(
        "second order",
        f"the reference reaches {hi:.0f} Angstrom, beyond twice the sensor's blue limit "
        f"({blue:.0f} Angstrom): second-order light of {blue:.0f}-{hi / 2:.0f} Angstrom "
        f"falls on the spectrum beyond {max(lo, 2 * blue):.0f} Angstrom with the colours "
        "of the blue, and strong second-order light stops the fit",
        f"put an order-blocking (long-pass) filter cutting below {hi / 2:.0f} Angstrom in "
        f"the beam, or calibrate only the part of the spectrum below {2 * blue:.0f} "
        "Angstrom")


def diagnose_failure(calibrator, prepared, data=None) -> list[Diagnosis]:
    """The causes found of a failed fit of a Bayer frame (empty: none found).

    Parameters
    ----------
    calibrator : `~specutils_colorcal.ColorFractionCalibrator`
    prepared : `~specutils_colorcal.calibrate.prepare.PreparedInput`
        The input that failed (its first frame's extraction is diagnosed).
    data : array-like, optional
        The raw frame as given (2-D); without it the frame-based checks (orientation,
        compact sources) are skipped.
    """
    found = []
    frames = getattr(prepared, "frames", ())
    extracted = frames[0][0] if frames else None
    axis = int(getattr(prepared, "dispersion_axis", 1))
    frame = None
    if data is not None and np.ndim(data) == 2:
        frame = np.asarray(data, dtype=float)
    turned = wrong_orientation(frame, axis) if frame is not None else None
    found.append(turned)
    if extracted is not None:
        found.append(narrow_tilted_trace(extracted))
        if frame is not None and turned is None:  # (a turned frame has no trace to search)
            found.append(compact_sources(frame if axis == 1 else frame.T, extracted))
        options, fit = calibrator.extraction_options, calibrator.fit_options
        found.append(no_background_room(extracted, options, fit))
    _, _, lam_ref = calibrator.initial_model(prepared.n_dispersion)
    found.append(second_order(calibrator.sensor, float(lam_ref[0]), float(lam_ref[-1])))
    return [d for d in found if d is not None]


def diagnosed_error(exc: ConvergenceError, diagnoses: list[Diagnosis]) -> ConvergenceError:
    """``exc`` with the advice to widen ``search_range`` replaced by the diagnoses
    (``exc`` itself when there are none)."""
    if not diagnoses:
        return exc
    text = str(exc)
    head = text.split("; widen search_range")[0].split("; give a closer reference")[0]
    causes = "; ".join(f"({i}) {d}" for i, d in enumerate(diagnoses, start=1))
    return ConvergenceError(f"{head}. Found: {causes}", params=exc.params, model=exc.model,
                            iterations=exc.iterations)
