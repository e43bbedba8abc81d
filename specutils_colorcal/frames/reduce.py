"""Calibration frames: a raw colour frame made ready for the calibrator.

The steps of a CCD reduction, in ccdproc's order and with its semantics, for raw
mosaics (every step works on float64 copies, so an unsigned 16-bit frame never wraps
around below zero):

* `remove_pedestal` - the offset a capture program added and recorded in ``PEDESTAL``;
* `reduce_frame` - bias (`ccdproc.subtract_bias`), dark scaled by exposure time
  (`ccdproc.subtract_dark`), a per-colour flat
  (`~specutils_colorcal.bayer.flat_correct_bayer`: ccdproc's ``flat_correct`` would
  imprint the flat lamp's colour) and a bad-pixel mask, in that order;
* `bad_pixel_mask` - hot and noisy pixels found in darks (the median of the darks
  combined with `ccdproc.Combiner`, and their pixel-by-pixel scatter).

What ccdproc does is used as it is; what is written here is what it has no form for (a
pedestal keyword, the per-colour flat, defects from a dark series).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import astropy.units as u
import numpy as np
from astropy.nddata import CCDData

from .._utils.header import keyword
from .._utils.validation import positive_float
from ..exceptions import FrameError

__all__ = ["remove_pedestal", "reduce_frame", "bad_pixel_mask"]


def _float_copy(ccd: CCDData, what: str) -> CCDData:
    if not isinstance(ccd, CCDData):
        raise TypeError(f"{what} must be a CCDData (read it with read_bayer_frame), got "
                        f"{type(ccd).__name__}")
    # one copy of the pixels (CCDData.copy would copy them, then the float conversion)
    unc = ccd.uncertainty
    return CCDData(np.array(ccd.data, dtype=np.float64), unit=ccd.unit,
                   mask=None if ccd.mask is None else np.array(ccd.mask),
                   uncertainty=None if unc is None
                   else unc.__class__(np.array(unc.array), unit=unc.unit),
                   meta=copy.deepcopy(ccd.meta), wcs=copy.deepcopy(ccd.wcs),
                   flags=copy.deepcopy(ccd.flags), psf=copy.deepcopy(ccd.psf))


def remove_pedestal(ccd: CCDData) -> CCDData:
    """The frame without the ``PEDESTAL`` offset its capture program added.

    Capture programs that add an offset record it in ``PEDESTAL`` with either sign:
    MaxIm DL (the SBIG convention) writes the value to *add* to get zero-based counts
    (``PEDESTAL = -100``), PixInsight the value to *subtract* (``PEDESTAL = 100``); both
    mean that 100 was added, so ``|PEDESTAL|`` is subtracted. ``SATURATE`` and
    ``LINLIMIT`` are lowered alike; ``PEDESTAL`` becomes 0 (so it is never removed
    twice) with a ``HISTORY`` line. A frame without it is returned as a float copy.

    Examples
    --------
    >>> from astropy.nddata import CCDData
    >>> from specutils_colorcal.frames.reduce import remove_pedestal
    >>> frame = CCDData([[110.0, 120.0]], unit="adu",
    ...                 meta={"PEDESTAL": -100, "SATURATE": 65535})
    >>> out = remove_pedestal(frame)
    >>> out.data, out.meta["SATURATE"], out.meta["PEDESTAL"]
    (array([[10., 20.]]), 65435.0, 0)
    """
    out = _float_copy(ccd, "the frame")
    value = keyword(out.meta, "PEDESTAL")
    if value is None:
        return out
    offset = _pedestal(value, keyword(out.meta, "SATURATE"))
    if offset == 0:
        return out
    np.subtract(out.data, offset, out=out.data)  # out holds a copy of its own
    for key in ("SATURATE", "LINLIMIT"):
        level = keyword(out.meta, key)
        if level is not None:
            out.meta[key] = float(level) - offset
    out.meta["PEDESTAL"] = 0
    out.meta["HISTORY"] = f"remove_pedestal: {offset:g} subtracted (PEDESTAL = {value})"
    return out


#: The largest pedestal a capture program adds (an offset beyond 32-bit counts is a
#: damaged header).
PEDESTAL_MAXIMUM = 2.0**32


def _pedestal(value, saturate) -> float:
    """``|PEDESTAL|`` checked: a finite number below the largest count (``SATURATE``)."""
    if isinstance(value, (bool, np.bool_)):
        value = repr(value)
    try:
        offset = abs(float(value))
    except (TypeError, ValueError):
        raise FrameError(f"keyword PEDESTAL = {value!r} is not a number; fix or delete the "
                         "keyword") from None
    if not np.isfinite(offset) or offset > PEDESTAL_MAXIMUM:
        raise FrameError(f"keyword PEDESTAL = {value!r} is not a plausible offset (a finite "
                         f"number of counts up to {PEDESTAL_MAXIMUM:g}); fix or delete the "
                         "keyword")
    try:
        level = None if saturate is None else float(saturate)
    except (TypeError, ValueError):
        level = None  # reported as SATURATE's own error where it is read
    if level is not None and np.isfinite(level) and offset >= level > 0:
        raise FrameError(f"keyword PEDESTAL = {value!r} is not below SATURATE = {saturate!r} "
                         "(the offset added to every pixel is smaller than the largest "
                         "count); fix or delete the keyword")
    return offset


def _same_shape(frame: CCDData, other: CCDData, what: str) -> None:
    if other.shape != frame.shape:
        name = (other.meta or {}).get("FILENAME")
        named = f"{what} {name}" if name else what
        raise FrameError(f"the {named} has shape {other.shape} but the frame {frame.shape}; "
                         f"use a {what} of the same binning and region of interest")


def _as_unit_of(frame: CCDData, other: CCDData, what: str) -> CCDData:
    if other.unit is None or frame.unit is None or other.unit == frame.unit:
        out = _float_copy(other, f"the {what}")
        out.unit = frame.unit
        return out
    try:
        factor = other.unit.to(frame.unit)
    except u.UnitConversionError:
        raise u.UnitsError(f"the {what} is in {other.unit} but the frame in {frame.unit}; "
                           "give calibration frames in the frame's unit") from None
    out = _float_copy(other, f"the {what}")
    out.data = out.data * factor
    out.unit = frame.unit
    return out


def _exposure(ccd: CCDData, what: str, key: str) -> float:
    """The exposure time ``key`` of a frame a dark is scaled by: a number > 0."""
    value = keyword(ccd.meta, key)
    name = (ccd.meta or {}).get("FILENAME")
    named = f"the {what} {name}" if name else f"the {what}"
    if value is None:
        raise FrameError(f"{named} has no {key} keyword, so the dark cannot be scaled to "
                         "the frame's exposure; add it (or --exptime for the frame)")
    try:
        seconds = float(value)
    except (TypeError, ValueError):
        seconds = float("nan")
    if isinstance(value, (bool, np.bool_)) or not np.isfinite(seconds) or seconds <= 0:
        raise FrameError(f"{named} has {key} = {value!r}: a dark is scaled by the ratio of "
                         f"the exposure times, which needs {key} > 0 (seconds) in the frame "
                         "and the dark; fix the header (or give --exptime for the frame)")
    return seconds


def _mask_array(mask, shape) -> np.ndarray:
    array = np.asarray(getattr(mask, "data", mask))
    if array.shape != shape:
        raise FrameError(f"the bad-pixel mask has shape {array.shape} but the frame "
                         f"{shape}; give a mask of the frame's shape")
    return array.astype(bool) if array.dtype == bool else array != 0


def reduce_frame(ccd: CCDData, *, bias: CCDData | None = None, dark: CCDData | None = None,
                 flat: CCDData | None = None, mask=None,
                 exposure_key: str = "EXPTIME") -> CCDData:
    """Bias, dark, flat and bad-pixel mask applied to a raw colour frame (ccdproc order).

    Parameters
    ----------
    ccd : `~astropy.nddata.CCDData`
        The raw frame (``PEDESTAL`` removed first, `remove_pedestal`).
    bias : `~astropy.nddata.CCDData`, optional
        Master bias, subtracted (`ccdproc.subtract_bias`).
    dark : `~astropy.nddata.CCDData`, optional
        Master dark *with the bias removed*, scaled by the ratio of the frames'
        ``exposure_key`` values and subtracted (`ccdproc.subtract_dark`); both frames
        need the keyword.
    flat : `~astropy.nddata.CCDData`, optional
        Master flat (bias and dark removed), normalised per colour
        (`~specutils_colorcal.bayer.flat_correct_bayer`).
    mask : array-like of bool or `~astropy.nddata.CCDData`, optional
        Bad pixels (True or non-zero), added to the frame's own mask.
    exposure_key : str
        Exposure-time keyword of the frame and the dark.

    Returns
    -------
    `~astropy.nddata.CCDData`
        A new float64 frame; ``meta`` keeps the frame's keywords with ccdproc's log.

    Raises
    ------
    FrameError
        A calibration frame of another shape, or a dark without exposure times.
    astropy.units.UnitsError
        A calibration frame in a unit that does not convert to the frame's.

    Examples
    --------
    >>> import numpy as np
    >>> from astropy.nddata import CCDData
    >>> from specutils_colorcal.frames.reduce import reduce_frame
    >>> raw = CCDData(np.full((2, 4), 1150, dtype=np.uint16), unit="adu",
    ...               meta={"BAYERPAT": "RGGB", "EXPTIME": 20.0})
    >>> bias = CCDData(np.full((2, 4), 1000.0), unit="adu")
    >>> dark = CCDData(np.full((2, 4), 25.0), unit="adu", meta={"EXPTIME": 10.0})
    >>> hot = np.zeros((2, 4), bool); hot[0, 1] = True
    >>> out = reduce_frame(raw, bias=bias, dark=dark, mask=hot)
    >>> out.data[0], out.mask[0]
    (array([100., 100., 100., 100.]), array([False,  True, False, False]))
    """
    import ccdproc

    frame = remove_pedestal(ccd)  # a float64 copy
    if bias is not None:
        _same_shape(frame, bias, "bias")
        frame = ccdproc.subtract_bias(frame, remove_pedestal(_as_unit_of(frame, bias, "bias")))
    if dark is not None:
        _same_shape(frame, dark, "dark")
        dark = remove_pedestal(_as_unit_of(frame, dark, "dark"))
        for what, item in (("frame", frame), ("dark", dark)):
            _exposure(item, what, exposure_key)
        frame = ccdproc.subtract_dark(frame, dark, exposure_time=exposure_key,
                                      exposure_unit=u.s, scale=True)
    if flat is not None:
        from ..bayer import flat_correct_bayer

        _same_shape(frame, flat, "flat")
        frame = flat_correct_bayer(frame, remove_pedestal(_float_copy(flat, "the flat")))
    if mask is not None:
        bad = _mask_array(mask, frame.shape)
        frame.mask = bad if frame.mask is None else (np.asarray(frame.mask, bool) | bad)
    return frame


def bad_pixel_mask(darks: Sequence[CCDData], *, threshold: float = 5.0) -> np.ndarray:
    """Hot and noisy pixels of a series of dark frames (True: bad).

    The darks are median-combined (`ccdproc.Combiner`); a pixel is *hot* when its
    median lies more than ``threshold`` robust sigma above the frame's median (sigma
    from the median absolute deviation), and, with three darks or more, *noisy* when its
    scatter between the darks is more than ``threshold`` times the typical pixel's
    (random-telegraph pixels). Dead pixels do not show in darks: find them in a flat
    (`ccdproc.ccdmask` of a ratio of two flats).

    Parameters
    ----------
    darks : sequence of `~astropy.nddata.CCDData`
        Dark frames of one exposure time, bias removed or not (alike).
    threshold : float
        In robust sigma.

    Returns
    -------
    numpy.ndarray of bool

    Examples
    --------
    >>> import numpy as np
    >>> from astropy.nddata import CCDData
    >>> from specutils_colorcal.frames.reduce import bad_pixel_mask
    >>> rng = np.random.default_rng(1)
    >>> darks = [CCDData(rng.normal(100, 5, (40, 40)), unit="adu") for _ in range(5)]
    >>> for d in darks:
    ...     d.data[3, 7] += 200   # a hot pixel
    >>> mask = bad_pixel_mask(darks)
    >>> int(mask.sum()), bool(mask[3, 7])
    (1, True)
    """
    from astropy.stats import mad_std
    from ccdproc import Combiner

    threshold = positive_float(threshold, "threshold")
    frames = [_float_copy(d, f"dark {i}") for i, d in enumerate(darks)]
    if not frames:
        raise ValueError("bad_pixel_mask needs at least one dark frame")
    for i, frame in enumerate(frames[1:], start=1):
        if frame.shape != frames[0].shape:
            raise FrameError(f"dark {i} has shape {frame.shape}, dark 0 {frames[0].shape}; "
                             "give darks of one camera set-up")
        frame.unit = frames[0].unit
    level = (np.asarray(Combiner(frames).median_combine().data, float) if len(frames) > 1
             else frames[0].data)
    centre = np.nanmedian(level)
    spread = mad_std(level, ignore_nan=True)  # 1.4826 MAD about the median, centre
    if not np.isfinite(spread) or spread <= 0:
        spread = float(np.nanstd(level)) or 1.0
    bad = ~np.isfinite(level) | (level - centre > threshold * spread)
    if len(frames) >= 3:
        scatter = np.std(np.stack([f.data for f in frames]), axis=0, ddof=1)
        typical = np.nanmedian(scatter)
        if np.isfinite(typical) and typical > 0:
            bad |= scatter > threshold * typical
    return bad
