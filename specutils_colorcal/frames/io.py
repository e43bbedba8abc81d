"""Colour-camera frames (FITS with ``BAYERPAT``, DSLR raw) in and out as `~astropy.nddata.CCDData`.

`read_bayer_frame` reads

* FITS frames as colour astro cameras write them (N.I.N.A., SharpCap, INDI, ASCOM,
  Siril): a 2-D image in the primary or first image HDU with ``BAYERPAT`` and
  optionally ``XBAYROFF``, ``YBAYROFF``, ``ROWORDER``, ``GAIN``, ``RDNOISE``,
  ``SATURATE``, ``EXPTIME``, ``BUNIT``;
* DSLR raw files (CR2, NEF, ARW, DNG, ...) through rawpy (the optional ``raw`` extra,
  `~specutils_colorcal.frames.raw`).

and always returns a float64 frame in top-down row order whose ``BAYERPAT`` names
``data[0:2, 0:2]`` (offsets applied and reset to 0, ``ROWORDER = 'TOP-DOWN'``), the
convention of `specutils_colorcal.bayer`. `write_bayer_frame` writes such a frame
back, top-down or bottom-up, so crops and flips survive a round trip. Files are opened
and checked by the reading core every reader shares
(`~specutils_colorcal.frames.reading`: the same errors for a missing, unreadable,
truncated or non-FITS file, or one without a 2-D image of numbers).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from astropy import units as u
from astropy.io import fits
from astropy.nddata import CCDData

from .._utils.files import atomic_output
from .._utils.header import keyword, set_keyword
from .._utils.warn import warn
from ..bayer.pattern import (check_ccd, check_row_order, frame_pattern, normalised_meta,
                             pattern_after_crop, resolve_pattern)
from ..detector import DETECTOR_KEYS, detector_keywords
from ..exceptions import FrameError, PatternError
from .raw import is_raw, read_raw_frame
from .ser import is_ser
from .reading import (FitsImage, ascii_name, checked_path, fits_unit, has_image,
                      mask_nonfinite, row_range, verify_checksums)
from .reduce import remove_pedestal

__all__ = ["read_bayer_frame", "write_bayer_frame", "fits_frame_shape"]

_STRUCTURAL = ("SIMPLE", "BITPIX", "NAXIS", "NAXIS1", "NAXIS2", "NAXIS3", "EXTEND",
               "BZERO", "BSCALE", "BLANK", "XTENSION", "PCOUNT", "GCOUNT", "EXTNAME",
               "EXTVER", "CHECKSUM", "DATASUM", "ZIMAGE", "ZBITPIX", "ZNAXIS")

#: What `read_bayer_frame` tells `~specutils_colorcal.frames.reading.FitsImage`.
_CFA_IMAGE = {"what": "CFA frame", "cfa": True, "hint": "pass a raw CFA frame"}


# --------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------
def _clean_header(header: fits.Header) -> fits.Header:
    out = header.copy()
    for key in _STRUCTURAL:
        out.remove(key, ignore_missing=True, remove_all=True)
    return out


#: Keywords the reader interprets: an unparsable value of one of them is an error.
_READ_KEYS = ("BAYERPAT", "XBAYROFF", "YBAYROFF", "ROWORDER", "BUNIT") + tuple(DETECTOR_KEYS)


def _parsable_header(header: fits.Header, source: str) -> fits.Header:
    """``header`` without unparsable cards (a FrameError if one is a keyword we read)."""
    dropped = []
    for index in reversed(range(len(header))):
        card = header.cards[index]
        try:
            card.value
        except (fits.VerifyError, ValueError) as exc:
            if card.keyword in _READ_KEYS:
                raise FrameError(f"{source}: keyword {card.keyword} has an unparsable value "
                                 f"({exc}); fix the header or give the value on the "
                                 "command line") from None
            dropped.append(card.keyword)
            del header[index]
    if dropped:
        warn(f"{source}: dropped unparsable header card(s) "
             f"{', '.join(reversed(dropped))}")
    return header


def _frame_header(image: FitsImage) -> fits.Header:
    """The image's header, less structural keywords, over the primary header's."""
    header = _parsable_header(_clean_header(image.header), image.source)
    hdul = image.hdul
    if image.index > 0 and isinstance(hdul[0], fits.PrimaryHDU):
        merged = _parsable_header(_clean_header(hdul[0].header), f"{image.path} HDU 0")
        merged.update(header)
        header = merged
    return header


_UNCERTAINTY_TYPES = ("StdDevUncertainty", "VarianceUncertainty", "InverseVariance")


def _extension(hdul, name: str, shape, flip: bool, stored: slice):
    """The ``stored`` rows (as on disk) of extension ``name``, top-down (None if absent)."""
    if name not in hdul or not has_image(hdul[name]):
        return None
    verify_checksums(hdul, hdul.index_of(name), hdul.filename() or "the file")
    found = tuple(hdul[name].shape)
    if found != tuple(shape):
        raise FrameError(f"the {name} extension has shape {found}, the image {shape}: it "
                         f"belongs to another frame; remove it or write the frame again")
    values = np.array(hdul[name].section[stored])
    return values[::-1] if flip else values


def _uncertainty(hdul, shape, flip: bool, stored: slice):
    values = _extension(hdul, "UNCERT", shape, flip, stored)
    if values is None:
        return None
    from astropy import nddata
    kind = str(hdul["UNCERT"].header.get("UTYPE", "StdDevUncertainty")).strip()
    if kind not in _UNCERTAINTY_TYPES:
        raise FrameError(f"the UNCERT extension's UTYPE = {kind!r} is not an uncertainty "
                         f"type ({', '.join(_UNCERTAINTY_TYPES)}); fix the header")
    cls = getattr(nddata, kind)
    if np.any(values < 0):
        raise FrameError(f"the UNCERT extension ({kind}) has negative values; an "
                         "uncertainty is >= 0: fix the extension or remove it")
    return cls(values.astype(np.float64))


def _given_keywords(keywords) -> dict:
    """``keywords`` (replacing the header's) without the None values, names upper-case."""
    if keywords is None:
        return {}
    if not hasattr(keywords, "items"):
        raise TypeError(f"keywords must be a dict of header keywords, got "
                        f"{type(keywords).__name__}")
    return {str(k).upper(): v for k, v in keywords.items() if v is not None}


def _read_fits(path: Path, hdu, pattern, unit, rows=None, keywords=None,
               default_unit=None) -> CCDData:
    with FitsImage(path, hdu=hdu, **_CFA_IMAGE) as image:
        source, shape, index = image.source, image.shape, image.index
        header = _frame_header(image)
        for key, value in keywords.items():  # the values given replace the header's
            header[key] = value
        try:
            top_pattern = resolve_pattern(header, shape=shape, pattern=pattern)
            order = header.get("ROWORDER")
            flip = order is not None and check_row_order(order) == "BOTTOM-UP"
        except PatternError as exc:
            raise PatternError(f"{source}: {exc}") from None
        except FrameError as exc:
            raise FrameError(f"{source}: {exc}") from None
        ny = shape[0]
        window = row_range(rows, ny, source)
        y0, y1 = (0, ny) if window is None else window
        data = image.read(window, flip=flip)  # float before arithmetic
        stored = image.stored_rows(window, flip)
        try:
            mask = _extension(image.hdul, "MASK", shape, flip, stored)
            uncertainty = _uncertainty(image.hdul, shape, flip, stored)
        except FrameError as exc:
            raise FrameError(f"{source}: {exc}") from None
        mask = None if mask is None else mask.astype(bool)
        the_unit = (u.Unit(default_unit) if unit is None and default_unit is not None
                    and not str(header.get("BUNIT", "")).strip()
                    else fits_unit(unit, header, source))
        if window is not None:
            top_pattern = pattern_after_crop(top_pattern, y0, 0)
    try:
        detector_keywords(header)
    except FrameError as exc:
        raise FrameError(f"{source}: {exc}") from None
    mask = mask_nonfinite(data, mask, source)
    meta = normalised_meta(header, top_pattern)
    meta["HISTORY"] = (f"read_bayer_frame: {ascii_name(path.name)} HDU {index}, BAYERPAT "
                       f"{top_pattern} at data[0,0] top-down"
                       + (", rows flipped from BOTTOM-UP" if flip else "")
                       + (f", rows {y0}:{y1} of {ny}" if window is not None else ""))
    if window is not None:
        meta["CROPY0"] = y0
    if "FILENAME" not in meta:
        meta["FILENAME"] = ascii_name(path.name)
    frame = CCDData(data, unit=the_unit, mask=mask, uncertainty=uncertainty, meta=meta)
    if not keyword(meta, "PEDESTAL"):
        return frame
    try:
        return remove_pedestal(frame)
    except FrameError as exc:
        raise FrameError(f"{source}: {exc}") from None


def read_bayer_frame(path: str | os.PathLike, *, hdu: int | str | None = None,
                     pattern: str | None = None,
                     unit: str | u.UnitBase | None = None, rows: slice | None = None,
                     keywords: dict | None = None,
                     default_unit: str | u.UnitBase | None = None) -> CCDData:
    """Read a raw colour-camera frame (FITS or DSLR raw) as a float64 `CCDData`.

    Parameters
    ----------
    path : str or os.PathLike
        A FITS file, or a DSLR raw file (suffix in
        `~specutils_colorcal.frames.raw.RAW_SUFFIXES`, read with rawpy).
    hdu : int or str, optional
        FITS HDU index or EXTNAME; default the primary HDU if it holds an image, else
        the first image extension.
    pattern : str, optional
        CFA pattern replacing the header's ``BAYERPAT`` (the header's offsets and
        ``ROWORDER`` still apply). For raw files it replaces the file's pattern (with
        a warning when they differ).
    unit : str or `~astropy.units.UnitBase`, optional
        Unit of the data; default ``BUNIT``, or ``adu`` with a
        `~specutils_colorcal.exceptions.ColorCalWarning` if there is none (raw files:
        ``adu``, no warning).
    rows : slice, optional
        Read only these rows (top-down, of the whole frame): e.g. the trace, when the
        rest of a large frame is not needed. The pattern is that of the first row read
        and ``meta["CROPY0"]`` records its index in the whole frame; pixel columns keep
        their positions.
    keywords : dict, optional
        Header keywords replacing the file's before they are read and checked
        (command-line values: ``GAIN``, ``RDNOISE``, ``EXPTIME``...; None values are
        ignored).
    default_unit : str or `~astropy.units.UnitBase`, optional
        Unit of a FITS file without ``BUNIT``, taken without a warning (a calibration
        frame read for a frame in that unit); ``unit`` and ``BUNIT`` win.

    Returns
    -------
    `~astropy.nddata.CCDData`
        float64 data in top-down row order (a ``ROWORDER = 'BOTTOM-UP'`` file's rows
        are flipped), less the offset a ``PEDESTAL`` keyword records
        (`~specutils_colorcal.frames.reduce.remove_pedestal`); NaN and infinite pixels masked
        (with a warning that counts them); ``MASK``/``UNCERT`` extensions as written by
        `write_bayer_frame` or `~astropy.nddata.CCDData.write` are read back. ``meta``
        is the header (less structural keywords) with ``BAYERPAT`` naming ``data[0:2, 0:2]``,
        ``XBAYROFF = YBAYROFF = 0``, ``ROWORDER = 'TOP-DOWN'``, the detector keywords
        (see `detector_keywords`), ``FILENAME`` and a ``HISTORY`` line. Raw files add
        ``SATURATE`` (white level less black), ``WHITELVL``, ``BLACKR``, ``BLACKG1``,
        ``BLACKG2``, ``BLACKB`` (subtracted) and ``RAWYOFF``/``RAWXOFF`` (position of the
        visible area in the full raw image).

    Raises
    ------
    FrameError
        Truncated or corrupt file, not FITS, no 2-D image, a cube or demosaiced RGB
        image, a monochrome frame, no ``BAYERPAT`` and no ``pattern``, malformed keywords.
    PatternError
        Unknown pattern, or a non-2x2 mosaic (X-Trans).
    FileNotFoundError
        No such file.
    UnsafePathError
        A directory, FIFO or device, not a regular file.
    PermissionError
        A file this process may not read.

    The file errors are those of every frame reader
    (`~specutils_colorcal.frames.reading`).

    Examples
    --------
    >>> import numpy as np, warnings
    >>> from astropy.io import fits
    >>> from specutils_colorcal.frames.io import read_bayer_frame
    >>> hdr = fits.Header({"BAYERPAT": "RGGB", "ROWORDER": "BOTTOM-UP", "BUNIT": "adu"})
    >>> path = getfixture("tmp_path") / "frame.fits"
    >>> fits.PrimaryHDU(np.arange(12, dtype=np.uint16).reshape(4, 3), hdr).writeto(path)
    >>> ccd = read_bayer_frame(path)
    >>> ccd.data[0], ccd.data.dtype, ccd.meta["BAYERPAT"], ccd.meta["ROWORDER"]
    (array([ 9., 10., 11.]), dtype('float64'), 'RGGB', 'TOP-DOWN')
    """
    path = checked_path(path)
    keywords = _given_keywords(keywords)
    if is_ser(path):
        raise FrameError(f"{path}: a SER video, not one frame: read it with "
                         "read_reduced_frame or stack_frames (its frames registered and "
                         "added), or one frame with read_ser(path).frame(i)")
    if is_raw(path):
        if hdu is not None:
            raise ValueError(f"{path}: hdu= applies to FITS files only, not raw files")
        ccd = read_raw_frame(path, pattern, unit)
        ccd.meta.update(keywords)
        window = row_range(rows, ccd.shape[0], str(path))
        if window is None:
            return ccd
        from ..bayer.steps import crop_bayer

        cropped = crop_bayer(ccd, window[0], window[1], 0, ccd.shape[1])
        cropped.meta["CROPY0"] = window[0]
        return cropped
    return _read_fits(path, hdu, pattern, unit, rows=rows, keywords=keywords,
                      default_unit=default_unit)


def fits_frame_shape(path: str | os.PathLike, *, hdu: int | str | None = None):
    """The shape of the image `read_bayer_frame` reads from a FITS file (from its header,
    no pixels read), or None for a DSLR raw file or a SER video.

    Examples
    --------
    >>> import numpy as np
    >>> from astropy.io import fits
    >>> from specutils_colorcal.frames.io import fits_frame_shape
    >>> path = getfixture("tmp_path") / "frame.fits"
    >>> fits.PrimaryHDU(np.zeros((4, 6), np.uint16)).writeto(path)
    >>> fits_frame_shape(path)
    (4, 6)
    """
    path = checked_path(path)
    if is_raw(path) or is_ser(path):
        return None
    with FitsImage(path, hdu=hdu, **_CFA_IMAGE) as image:
        return image.shape


# --------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------
def write_bayer_frame(ccd: CCDData, path: str | os.PathLike, *, overwrite: bool = False,
                      row_order: str = "TOP-DOWN") -> Path:
    """Write a CFA frame to FITS with the colour-camera keyword conventions.

    Parameters
    ----------
    ccd : `~astropy.nddata.CCDData`
        The mosaic; its pattern comes from ``meta`` (see
        `~specutils_colorcal.bayer.frame_pattern`). The array is taken as top-down
        (its first row at the top).
    path : str or os.PathLike
        Output FITS file, written to a temporary file and renamed, so an interrupted
        write leaves nothing half-written.
    overwrite : bool, optional
        Replace an existing file; otherwise
        `~specutils_colorcal.exceptions.OutputExistsError`.
    row_order : {'TOP-DOWN', 'BOTTOM-UP'}, optional
        Row order on disk. ``'BOTTOM-UP'`` stores the rows bottom first (the FITS
        display convention); ``BAYERPAT`` always names the top-down image, so
        `read_bayer_frame` returns the same array and pattern either way.

    Returns
    -------
    pathlib.Path
        The written file. Data are float64 in the primary HDU with ``BUNIT``; a mask
        and uncertainty go to ``MASK`` and ``UNCERT`` extensions (the layout of
        `~astropy.nddata.CCDData.write`); every HDU has ``CHECKSUM`` and ``DATASUM``
        (verified when it is read back).

    Examples
    --------
    >>> import numpy as np
    >>> from astropy.nddata import CCDData
    >>> from specutils_colorcal.frames.io import read_bayer_frame, write_bayer_frame
    >>> ccd = CCDData(np.arange(12.).reshape(3, 4), unit="adu",
    ...               meta={"BAYERPAT": "GBRG", "GAIN": 1.5})
    >>> path = write_bayer_frame(ccd, getfixture("tmp_path") / "out.fits",
    ...                          row_order="BOTTOM-UP")
    >>> back = read_bayer_frame(path)
    >>> np.array_equal(back.data, ccd.data), back.meta["BAYERPAT"], back.meta["GAIN"]
    (True, 'GBRG', 1.5)
    """
    check_ccd(ccd)
    if not isinstance(overwrite, (bool, np.bool_)):
        raise TypeError(f"overwrite must be True or False, got {overwrite!r}")
    order = check_row_order(row_order, "row_order")
    pattern = frame_pattern(ccd)
    flip = order == "BOTTOM-UP"
    unc = ccd.uncertainty
    stored = CCDData(
        np.array(ccd.data[::-1] if flip else ccd.data, dtype=np.float64),
        unit=ccd.unit, wcs=None,
        mask=None if ccd.mask is None
        else np.array(ccd.mask[::-1] if flip else ccd.mask, dtype=bool),
        uncertainty=None if unc is None
        else unc.__class__(np.array(unc.array[::-1] if flip else unc.array, dtype=float),
                           unit=unc.unit),
        meta=normalised_meta(ccd.meta, pattern))
    hdul = stored.to_hdu(hdu_mask="MASK", hdu_uncertainty="UNCERT", hdu_flags=None)
    header = hdul[0].header
    set_keyword(header, "ROWORDER", order, "order of the rows on disk")
    header["HISTORY"] = (f"write_bayer_frame: ROWORDER {order}, BAYERPAT {pattern} names "
                         "the top-down image")
    with atomic_output(path, overwrite=overwrite) as tmp:
        hdul.writeto(tmp, checksum=True)
    return Path(path)
