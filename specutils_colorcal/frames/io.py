"""Reading and writing raw colour-camera frames as `~astropy.nddata.CCDData`.

`read_bayer_frame` reads

* FITS frames as colour astro cameras write them (N.I.N.A., SharpCap, INDI, ASCOM,
  Siril): a 2-D image in the primary or first image HDU with ``BAYERPAT`` and
  optionally ``XBAYROFF``, ``YBAYROFF``, ``ROWORDER``, ``GAIN``, ``RDNOISE``,
  ``SATURATE``, ``EXPTIME``, ``BUNIT``;
* DSLR raw files (CR2, NEF, ARW, DNG, ...) through rawpy (the optional ``raw`` extra).

and always returns a float64 frame in top-down row order whose ``BAYERPAT`` names
``data[0:2, 0:2]`` (offsets applied and reset to 0, ``ROWORDER = 'TOP-DOWN'``), the
convention of `specutils_colorcal.bayer`. `write_bayer_frame` writes such a frame
back, top-down or bottom-up, so crops and flips survive a round trip.
"""

from __future__ import annotations

import numbers
import os
from pathlib import Path

import numpy as np
from astropy import units as u
from astropy.io import fits
from astropy.nddata import CCDData

from .._utils.files import atomic_output
from .._utils.header import keyword, set_keyword
from .._utils.warn import warn
from ..bayer.pattern import (cfa_labels, check_ccd, check_row_order, frame_pattern,
                             normalised_meta, pattern_after_crop, resolve_pattern,
                             validate_pattern)
from ..detector import DETECTOR_KEYS, detector_keywords
from ..exceptions import FrameError, PatternError
from .monochrome import read_filter_frame
from .reduce import remove_pedestal

__all__ = ["read_bayer_frame", "write_bayer_frame", "read_filter_frame", "detector_keywords",
           "RAW_SUFFIXES", "ascii_name", "fits_frame_shape"]

#: File name suffixes read through rawpy (anything else is read as FITS).
RAW_SUFFIXES = (".dng", ".cr2", ".cr3", ".crw", ".nef", ".nrw", ".arw", ".srf", ".sr2",
                ".raf", ".orf", ".rw2", ".pef", ".srw", ".3fr", ".erf", ".kdc", ".dcr",
                ".mrw", ".mef", ".mos", ".iiq", ".x3f", ".raw", ".rwl")

_STRUCTURAL = ("SIMPLE", "BITPIX", "NAXIS", "NAXIS1", "NAXIS2", "NAXIS3", "EXTEND",
               "BZERO", "BSCALE", "BLANK", "XTENSION", "PCOUNT", "GCOUNT", "EXTNAME",
               "EXTVER", "CHECKSUM", "DATASUM", "ZIMAGE", "ZBITPIX", "ZNAXIS")


# --------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------
def _as_path(path) -> Path:
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}")
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file; check the path")
    return path


def _is_raw(path: Path) -> bool:
    if path.suffix.lower() in RAW_SUFFIXES:
        return True
    with open(path, "rb") as stream:
        head = stream.read(6)
    # FITS starts with 'SIMPLE'; TIFF-based raw formats with 'II*' or 'MM*'
    return head[:4] in (b"II*\x00", b"MM\x00*")


def _unit(unit, header, source: str):
    if unit is not None:
        if not isinstance(unit, (str, u.UnitBase)):
            raise TypeError(f"unit must be a str or astropy unit, got {type(unit).__name__}")
        try:
            return u.Unit(unit)
        except ValueError:
            raise ValueError(f"unit={unit!r} is not a unit astropy knows") from None
    bunit = header.get("BUNIT") if header is not None else None
    if bunit is None or (isinstance(bunit, str) and not bunit.strip()):
        warn(f"{source}: no BUNIT keyword; assuming the data are in adu "
             "(pass unit= to say otherwise)")
        return u.adu
    try:
        return u.Unit(str(bunit).strip(), parse_strict="raise")
    except ValueError:
        raise FrameError(f"{source}: keyword BUNIT = {bunit!r} is not a unit astropy knows; "
                         "fix the header or pass unit=") from None


def _open_fits(path: Path):
    """HDUList of ``path`` with every header read (a truncated file is refused) and no
    data loaded yet: only the HDUs used are (a file with hundreds of extensions costs
    their headers, not their data).

    astropy's own warnings while it opens the file (a truncated file, extra bytes after
    the last HDU) are left to the caller's filters: recording them would take
    `warnings.catch_warnings`, which is not thread-safe. The truncation is found from
    the HDUs' extents instead (the numbers astropy's warning compares), also when the
    filters turn that warning into an error. An uncompressed file is opened here, so that
    it is closed also when astropy stops half way (it would leave its own file open); a
    compressed one (no ``SIMPLE`` card at its start) is left to astropy.
    """
    handle = None
    try:
        handle = open(path, "rb")
        plain = handle.read(6) == b"SIMPLE"
        handle.seek(0)
        if not plain:
            handle.close()
        hdul = fits.open(handle if plain else path, memmap=False, lazy_load_hdus=False)
    except Exception as exc:  # astropy raises OSError, ValueError, TypeError, ...
        if handle is not None:
            handle.close()
        what = ("the FITS file is truncated" if "truncated" in str(exc)
                else "not a readable FITS file")
        raise FrameError(f"{path}: {what} ({exc}); the file is incomplete or corrupt, "
                         "copy it again from the camera") from None
    size = os.path.getsize(path)
    # (each HDU's own fileinfo: the HDUList's checks the cards, which warns for bad ones)
    expected = max((info["datLoc"] + info["datSpan"]
                    for info in (hdu.fileinfo() for hdu in hdul) if info), default=0)
    if plain and expected > size:
        hdul.close()
        raise FrameError(f"{path}: the FITS file is truncated (it holds {size} bytes, its "
                         f"headers announce {expected}); copy it again from the camera")
    return hdul


def _is_image(hdu) -> bool:
    return isinstance(hdu, (fits.PrimaryHDU, fits.ImageHDU, fits.CompImageHDU))


def _has_image(hdu) -> bool:
    """An image HDU with pixels (from its header: no data read)."""
    return _is_image(hdu) and len(hdu.shape) >= 1 and min(hdu.shape) > 0


def _pick_hdu(hdul, hdu, path: Path):
    """The image HDU to read and its index."""
    if hdu is not None:
        if isinstance(hdu, bool) or not isinstance(hdu, (numbers.Integral, str)):
            raise TypeError(f"hdu must be an HDU index or EXTNAME, got {hdu!r}")
        try:
            index = hdul.index_of(hdu)
        except (KeyError, IndexError):
            raise FrameError(f"{path}: has no HDU {hdu!r} ({len(hdul)} HDUs)") from None
        if not _has_image(hdul[index]):
            raise FrameError(f"{path}: HDU {hdu!r} is not an image with data")
        return hdul[index], index
    for index, item in enumerate(hdul):
        if _has_image(item):
            return item, index
    raise FrameError(f"{path}: no 2-D image HDU (HDUs: "
                     f"{', '.join(type(h).__name__ for h in hdul)}); pass a raw CFA frame")


def _check_image_array(shape, dtype, source: str) -> None:
    shape, ndim = tuple(shape), len(shape)
    if ndim == 3 and 3 in (shape[0], shape[-1]):
        raise FrameError(f"{source}: shape {shape} is an already-demosaiced RGB image; "
                         "save the raw CFA mosaic instead (turn debayering off)")
    if ndim != 2:
        raise FrameError(f"{source}: the image has shape {shape} ({ndim}-D); a CFA "
                         "frame is one 2-D mosaic - extract a single frame of the cube")
    kind = np.dtype(dtype).kind
    if kind == "b" or kind == "c" or kind not in "uif":
        raise FrameError(f"{source}: {dtype} data cannot be a CFA frame of counts")
    if min(shape) < 2:
        raise FrameError(f"{source}: shape {shape} is smaller than one 2x2 CFA cell")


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


def ascii_name(name: str) -> str:
    """``name`` in printable ASCII, as a FITS header value must be: other characters as
    Python escapes (``lämp.fits`` -> ``l\\xe4mp.fits``).

    Examples
    --------
    >>> from specutils_colorcal.frames.io import ascii_name
    >>> print(ascii_name("lämp é.fits"))
    l\xe4mp \xe9.fits
    """
    text = str(name).encode("ascii", "backslashreplace").decode("ascii")
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def _mask_nonfinite(data: np.ndarray, mask, source: str):
    bad = ~np.isfinite(data)
    count = int(bad.sum())
    if count == data.size:
        raise FrameError(f"{source}: every pixel is NaN or infinite")
    if count:
        warn(f"{source}: {count} NaN or infinite pixel{'s' if count > 1 else ''} "
             "masked")
        mask = bad if mask is None else (mask | bad)
    return mask


_UNCERTAINTY_TYPES = ("StdDevUncertainty", "VarianceUncertainty", "InverseVariance")


def _extension(hdul, name: str, shape, flip: bool, stored: slice):
    """The ``stored`` rows (as on disk) of extension ``name``, top-down (None if absent)."""
    if name not in hdul or not _has_image(hdul[name]):
        return None
    found = tuple(hdul[name].shape)
    if found != tuple(shape):
        raise FrameError(f"the {name} extension has shape {found}, the image {shape}: it "
                         f"belongs to another frame; remove it or write the frame again")
    values = np.array(hdul[name].section[stored])
    return values[::-1] if flip else values


def _read_rows(item, stored: slice, flip: bool) -> np.ndarray:
    """The ``stored`` rows of image HDU ``item`` as float64, top-down, read in chunks of
    rows from the file (never the whole image at once in its own type)."""
    n = stored.stop - stored.start
    data = np.empty((n, item.shape[1]), dtype=np.float64)
    step = max(2, 2**21 // max(item.shape[1], 1))
    for a in range(0, n, step):
        b = min(a + step, n)
        rows = np.asarray(item.section[stored.start + a:stored.start + b])
        if flip:
            data[n - b:n - a] = rows[::-1]
        else:
            data[a:b] = rows
    return data


def _readable(read, args, path):
    """``read[args]`` (a section) or ``read(*args)``; a FrameError if the file's data
    cannot be read."""
    try:
        return read(*args) if callable(read) else read[args]
    except (OSError, ValueError) as exc:
        raise FrameError(f"{path}: not a readable FITS file ({exc}); the file is "
                         "incomplete or corrupt, copy it again from the camera") from None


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


def _row_range(rows, ny: int, source: str) -> tuple[int, int] | None:
    """(first, stop) top-down rows selected by ``rows``, or None for all."""
    if rows is None:
        return None
    if not isinstance(rows, slice):
        raise TypeError(f"rows must be a slice of top-down rows, got {rows!r}")
    selected = range(ny)[rows]
    if selected.step != 1 or len(selected) < 2:
        raise ValueError(f"{source}: rows={rows!r} must select at least 2 consecutive rows "
                         f"of the {ny} in the frame, with step 1")
    return selected.start, selected.stop


def _read_fits(path: Path, hdu, pattern, unit, rows=None) -> CCDData:
    hdul = _open_fits(path)
    with hdul:
        item, index = _pick_hdu(hdul, hdu, path)
        source = f"{path} HDU {index}"
        _check_image_array(item.shape, _readable(item.section, (slice(0, 1),) * len(item.shape),
                                                 path).dtype, source)
        header = _parsable_header(_clean_header(item.header), source)
        if index > 0 and isinstance(hdul[0], fits.PrimaryHDU):
            merged = _parsable_header(_clean_header(hdul[0].header), f"{path} HDU 0")
            merged.update(header)
            header = merged
        shape = tuple(item.shape)
        try:
            top_pattern = resolve_pattern(header, shape=shape, pattern=pattern)
            order = header.get("ROWORDER")
            flip = order is not None and check_row_order(order) == "BOTTOM-UP"
        except PatternError as exc:
            raise PatternError(f"{source}: {exc}") from None
        except FrameError as exc:
            raise FrameError(f"{source}: {exc}") from None
        ny = shape[0]
        window = _row_range(rows, ny, source)
        y0, y1 = (0, ny) if window is None else window
        stored = slice(ny - y1, ny - y0) if flip else slice(y0, y1)
        data = _readable(_read_rows, (item, stored, flip), path)  # float before arithmetic
        try:
            mask = _extension(hdul, "MASK", shape, flip, stored)
            uncertainty = _uncertainty(hdul, shape, flip, stored)
        except FrameError as exc:
            raise FrameError(f"{source}: {exc}") from None
        mask = None if mask is None else mask.astype(bool)
        the_unit = _unit(unit, header, source)
        if window is not None:
            top_pattern = pattern_after_crop(top_pattern, y0, 0)
    try:
        detector_keywords(header)
    except FrameError as exc:
        raise FrameError(f"{source}: {exc}") from None
    mask = _mask_nonfinite(data, mask, source)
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
    return remove_pedestal(frame) if keyword(meta, "PEDESTAL") else frame


# --------------------------------------------------------------------------------------
# DSLR raw
# --------------------------------------------------------------------------------------
def _raw_pattern(raw, source: str) -> tuple[str, np.ndarray]:
    """CFA pattern of ``raw_image_visible[0, 0]`` and the 2x2 colour-index cell."""
    cell = raw.raw_pattern
    if cell is None:
        raise FrameError(f"{source}: the raw file has no colour filter array "
                         "(a monochrome camera); colour calibration needs a Bayer sensor")
    cell = np.asarray(cell)
    if cell.shape != (2, 2):
        raise PatternError(f"{source}: a {cell.shape[0]}x{cell.shape[1]} colour filter array "
                           "(e.g. Fuji X-Trans) is not supported: only 2x2 Bayer patterns are")
    desc = raw.color_desc
    desc = desc.decode("ascii") if isinstance(desc, bytes) else str(desc)
    try:
        letters = "".join(desc[int(i)] for i in cell.ravel())
    except IndexError:
        raise PatternError(f"{source}: raw_pattern {cell.tolist()} does not index "
                           f"color_desc {desc!r}") from None
    try:
        return validate_pattern(letters), cell
    except PatternError as exc:
        raise PatternError(f"{source}: colours {desc!r} at {cell.tolist()} give {exc}") \
            from None


def _check_raw_colors(raw, cell: np.ndarray, shape, source: str) -> None:
    colors = getattr(raw, "raw_colors_visible", None)
    if colors is None:
        return
    colors = np.asarray(colors)
    expected = np.tile(cell, ((shape[0] + 1) // 2, (shape[1] + 1) // 2))[:shape[0], :shape[1]]
    if colors.shape != tuple(shape) or not np.array_equal(colors, expected):
        raise PatternError(f"{source}: the colour of the visible pixels does not repeat with "
                           "a 2x2 period; this mosaic is not supported")


def _frame_from_raw(raw, source: str, pattern, unit) -> CCDData:
    """CCDData from an open rawpy object (or anything with its attributes)."""
    visible = np.asarray(raw.raw_image_visible)
    _check_image_array(visible.shape, visible.dtype, source)
    file_pattern, cell = _raw_pattern(raw, source)
    _check_raw_colors(raw, cell, visible.shape, source)
    black = np.asarray(raw.black_level_per_channel, dtype=np.float64)
    white = float(raw.white_level)
    index = np.tile(cell, ((visible.shape[0] + 1) // 2,
                           (visible.shape[1] + 1) // 2))[:visible.shape[0], :visible.shape[1]]
    data = np.array(visible, dtype=np.float64) - black[index]  # copies out of the file
    use = file_pattern
    if pattern is not None:
        use = validate_pattern(pattern)
        if use != file_pattern:
            warn(f"{source}: pattern={use!r} overrides the file's {file_pattern}")
    meta = fits.Header()
    labels = cfa_labels(file_pattern, (2, 2))
    cell_black = black[cell]
    for label, value in zip(labels.ravel(), cell_black.ravel()):
        meta[f"BLACK{label}"] = (float(value), f"black level of {label} subtracted (ADU)")
    meta["WHITELVL"] = (white, "raw white level (ADU, before black subtraction)")
    meta["SATURATE"] = (white - float(black.max()), "saturation after black subtraction")
    sizes = getattr(raw, "sizes", None)
    if sizes is not None:
        meta["RAWYOFF"] = (int(sizes.top_margin), "first visible row in the raw image")
        meta["RAWXOFF"] = (int(sizes.left_margin), "first visible column in the raw image")
    meta = normalised_meta(meta, use)
    meta["FILENAME"] = ascii_name(Path(source).name)
    meta["HISTORY"] = (f"read_bayer_frame: raw {ascii_name(Path(source).name)}, "
                       "raw_image_visible, "
                       f"black level subtracted per channel, BAYERPAT {use}")
    the_unit = u.adu if unit is None else _unit(unit, None, source)
    mask = _mask_nonfinite(data, None, source)
    return CCDData(data, unit=the_unit, mask=mask, meta=meta)


def _read_raw(path: Path, pattern, unit) -> CCDData:
    try:
        import rawpy
    except ImportError:
        raise ImportError(f"{path}: reading DSLR raw files needs rawpy; install it with "
                          "pip install 'specutils-colorcal[raw]'") from None
    try:
        raw = rawpy.imread(str(path))
    except (rawpy.LibRawError, OSError, ValueError) as exc:
        raise FrameError(f"{path}: rawpy cannot read this raw file ({exc}); it is corrupt "
                         "or of an unsupported camera") from None
    with raw:
        return _frame_from_raw(raw, str(path), pattern, unit)


def read_bayer_frame(path: str | os.PathLike, *, hdu: int | str | None = None,
                     pattern: str | None = None,
                     unit: str | u.UnitBase | None = None, rows: slice | None = None) -> CCDData:
    """Read a raw colour-camera frame (FITS or DSLR raw) as a float64 `CCDData`.

    Parameters
    ----------
    path : str or os.PathLike
        A FITS file, or a DSLR raw file (suffix in `RAW_SUFFIXES`, read with rawpy).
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
        Truncated or corrupt file, no 2-D image, a cube or demosaiced RGB image, a
        monochrome frame, no ``BAYERPAT`` and no ``pattern``, malformed keywords.
    PatternError
        Unknown pattern, or a non-2x2 mosaic (X-Trans).
    FileNotFoundError
        No such file.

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
    path = _as_path(path)
    if _is_raw(path):
        if hdu is not None:
            raise ValueError(f"{path}: hdu= applies to FITS files only, not raw files")
        ccd = _read_raw(path, pattern, unit)
        window = _row_range(rows, ccd.shape[0], str(path))
        if window is None:
            return ccd
        from ..bayer.steps import crop_bayer

        cropped = crop_bayer(ccd, window[0], window[1], 0, ccd.shape[1])
        cropped.meta["CROPY0"] = window[0]
        return cropped
    return _read_fits(path, hdu, pattern, unit, rows=rows)


def fits_frame_shape(path: str | os.PathLike, *, hdu: int | str | None = None):
    """The shape of the image `read_bayer_frame` reads from a FITS file (from its header,
    no pixels read), or None for a DSLR raw file.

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
    path = _as_path(path)
    if _is_raw(path):
        return None
    with _open_fits(path) as hdul:
        return tuple(_pick_hdu(hdul, hdu, path)[0].shape)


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
        `~astropy.nddata.CCDData.write`).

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
        hdul.writeto(tmp)
    return Path(path)
