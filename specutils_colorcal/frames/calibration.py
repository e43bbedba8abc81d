"""A raw frame read from disk with its calibration frames applied (CLI and batch).

`read_reduced_frame` reads the frame (`~specutils_colorcal.frames.io.read_bayer_frame`) and the
bias, dark, flat and bad-pixel mask files named, the same rows of each when only the
trace's rows are read, and applies them (`~specutils_colorcal.frames.reduce.reduce_frame`).
Calibration frames read once are kept for the next frame of a batch (read again when
the file has changed since).
"""

from __future__ import annotations

import functools
import os

import numpy as np
from astropy.io import fits

from .._utils.validation import positive_float
from ..exceptions import FrameError
from .io import read_bayer_frame
from .reduce import reduce_frame

__all__ = ["CALIBRATION_KEYS", "read_reduced_frame", "read_mask"]

#: The calibration settings `read_reduced_frame` takes (CLI options of the same names).
CALIBRATION_KEYS = ("bias", "dark", "flat", "mask", "linearity_limit")


def _rows_key(rows):
    return None if rows is None else (rows.start, rows.stop)


def _stamp(path: str):
    """(modification time, size) of a file: part of the cache keys, so that a file
    rewritten under the same name is read again (None when it cannot be read)."""
    try:
        info = os.stat(path)
    except OSError:
        return None
    return info.st_mtime_ns, info.st_size


def _read_only(ccd):
    """``ccd`` with its arrays made read-only: a cached frame is shared by every caller
    (and thread); `reduce_frame` copies what it uses, and a change would raise."""
    for array in (ccd.data, ccd.mask, getattr(ccd.uncertainty, "array", None)):
        if isinstance(array, np.ndarray):
            array.setflags(write=False)
    return ccd


@functools.lru_cache(maxsize=8)
def _calibration_frame(path: str, pattern, fallback, rows_key, stamp=None):
    rows = None if rows_key is None else slice(*rows_key)
    try:
        return _read_only(read_bayer_frame(path, pattern=pattern, rows=rows))
    except FrameError as exc:
        # a bias or dark written without BAYERPAT: it shares the frame's layout
        if pattern is not None or fallback is None or "BAYERPAT" not in str(exc):
            raise
        return _read_only(read_bayer_frame(path, pattern=fallback, rows=rows))


def _file_pattern(path) -> str | None:
    """The BAYERPAT a FITS file's headers give (None for raw files or without one)."""
    try:
        with fits.open(path) as hdul:
            for hdu in hdul:
                if "BAYERPAT" in hdu.header:
                    return str(hdu.header["BAYERPAT"]).strip().upper()
    except OSError:
        return None
    return None


@functools.lru_cache(maxsize=4)
def _mask_file(path: str, rows_key, stamp=None):
    mask = read_mask(path, rows=None if rows_key is None else slice(*rows_key))
    mask.setflags(write=False)  # shared by every caller, as the frames above
    return mask


def read_mask(path: str | os.PathLike, *, rows: slice | None = None) -> np.ndarray:
    """A bad-pixel mask file (FITS image, non-zero = bad) as a boolean array.

    The first image HDU is read, top-down as written (as `colorcal badpix` writes it;
    ``ROWORDER = 'BOTTOM-UP'`` is flipped); ``rows`` selects rows of the whole frame.

    Raises
    ------
    FrameError
        Not a FITS file with a 2-D image.
    """
    try:
        with fits.open(path) as hdul:
            for hdu in hdul:
                if hdu.is_image and hdu.data is not None and np.ndim(hdu.data) == 2:
                    data = np.asarray(hdu.data)
                    if str(hdu.header.get("ROWORDER", "TOP-DOWN")).upper() == "BOTTOM-UP":
                        data = data[::-1]
                    mask = data != 0
                    return mask if rows is None else mask[rows]
    except OSError as exc:
        raise FrameError(f"{path}: not a readable FITS mask ({exc})") from None
    raise FrameError(f"{path}: no 2-D image HDU holds a mask; write it with "
                     "'colorcal badpix' or as a FITS image (non-zero = bad)")


def read_reduced_frame(path: str | os.PathLike, *, pattern: str | None = None,
                       rows: slice | None = None, bias=None, dark=None, flat=None,
                       mask=None, linearity_limit: float | None = None):
    """Read a raw frame and apply the calibration files named.

    Parameters
    ----------
    path : str or os.PathLike
        The raw frame (FITS or DSLR raw).
    pattern : str, optional
        CFA pattern replacing ``BAYERPAT`` (of every frame read).
    rows : slice, optional
        Rows to read (of the frame and of every calibration frame).
    bias, dark, flat, mask : str or os.PathLike, optional
        Master bias, master dark (bias removed; scaled by ``EXPTIME``), master flat and
        bad-pixel mask files. A bias or dark without ``BAYERPAT`` takes the frame's.
    linearity_limit : float, optional
        Counts above which the detector is not linear, written as ``LINLIMIT`` (after
        the bias: pixels at or above it are excluded like saturated ones).

    Returns
    -------
    `~astropy.nddata.CCDData`
    """
    key = _rows_key(rows)
    frame = read_bayer_frame(path, pattern=pattern, rows=rows)
    fallback = None if pattern is not None else _file_pattern(path)
    loaded = {name: None if value is None else _calibration_frame(
        os.fspath(value), pattern, fallback, key, _stamp(os.fspath(value)))
        for name, value in (("bias", bias), ("dark", dark), ("flat", flat))}
    bad = None if mask is None else _mask_file(os.fspath(mask), key, _stamp(os.fspath(mask)))
    if any(v is not None for v in loaded.values()) or bad is not None:
        frame = reduce_frame(frame, mask=bad, **loaded)
    if linearity_limit is not None:
        limit = positive_float(linearity_limit, "linearity_limit")
        frame.meta["LINLIMIT"] = limit
    return frame
