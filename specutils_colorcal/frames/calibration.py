"""A raw frame read from disk with its calibration frames applied (CLI and batch).

`read_reduced_frame` reads the frame (`~specutils_colorcal.frames.io.read_bayer_frame`) and the
bias, dark, flat and bad-pixel mask files named, the same rows of each when only the
trace's rows are read, and applies them (`~specutils_colorcal.frames.reduce.reduce_frame`).
Every file is read by the reading core all frame readers share
(`~specutils_colorcal.frames.reading`: the same errors). Calibration frames and masks
read once are kept for the next frame of a batch, in a cache bounded in bytes and read
again when the file has changed (`~specutils_colorcal.frames.cache`: `clear_cache`,
`set_cache_limit`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .._utils.validation import positive_float
from ..exceptions import FrameError
from .cache import CALIBRATION_FILES
from .io import read_bayer_frame
from .raw import is_raw
from .reading import FitsImage, row_range
from .reduce import reduce_frame

__all__ = ["CALIBRATION_KEYS", "read_reduced_frame", "read_mask"]

#: The calibration settings `read_reduced_frame` takes (CLI options of the same names).
CALIBRATION_KEYS = ("bias", "dark", "flat", "mask", "linearity_limit")

_MASK_IMAGE = {"what": "bad-pixel mask",
               "hint": "write it with 'colorcal badpix' or as a FITS image (non-zero = bad)"}


def _rows_key(rows):
    return None if rows is None else (rows.start, rows.stop)


def _calibration_frame(path: str, pattern, fallback, rows):
    def read():
        try:
            return read_bayer_frame(path, pattern=pattern, rows=rows)
        except FrameError as exc:
            # a bias or dark written without BAYERPAT: it shares the frame's layout
            if pattern is not None or fallback is None or "BAYERPAT" not in str(exc):
                raise
            return read_bayer_frame(path, pattern=fallback, rows=rows)

    return CALIBRATION_FILES.get(path, ("frame", pattern, fallback, _rows_key(rows)), read)


def _file_pattern(path) -> str | None:
    """The BAYERPAT of the image `read_bayer_frame` reads from ``path`` (its HDU's header,
    else the primary header's); None for a raw file or without one. The frame has just
    been read: its warnings are not given again."""
    if is_raw(Path(path)):
        return None
    with FitsImage(path, what="CFA frame", cfa=True) as image:
        for header in (image.header, image.hdul[0].header):
            if "BAYERPAT" in header:
                return str(header["BAYERPAT"]).strip().upper()
    return None


def read_mask(path: str | os.PathLike, *, rows: slice | None = None) -> np.ndarray:
    """A bad-pixel mask file (FITS image, non-zero = bad) as a boolean array.

    The first image HDU with pixels is read, top-down as written (as `colorcal badpix`
    writes it; ``ROWORDER = 'BOTTOM-UP'`` is flipped); ``rows`` selects rows of the
    whole frame.

    Raises
    ------
    FrameError
        Not FITS, truncated or corrupt, no image HDU, an image that is not 2-D or not of
        numbers (each message names the file).
    FileNotFoundError, UnsafePathError, PermissionError
        No such file, not a regular file, or one this process may not read (as for
        every frame reader, `~specutils_colorcal.frames.reading`).

    Examples
    --------
    >>> import numpy as np
    >>> from astropy.io import fits
    >>> from specutils_colorcal.frames import read_mask
    >>> path = getfixture("tmp_path") / "mask.fits"
    >>> fits.PrimaryHDU(np.array([[0, 1], [0, 0], [2, 0]], np.uint8)).writeto(path)
    >>> read_mask(path, rows=slice(1, 3))
    array([[False, False],
           [ True, False]])
    """
    with FitsImage(path, **_MASK_IMAGE) as image:
        window = row_range(rows, image.shape[0], image.source)
        flip = str(image.header.get("ROWORDER", "TOP-DOWN")).strip().upper() == "BOTTOM-UP"
        return image.read(window, flip=flip, as_mask=True)


def _mask_file(path: str, rows):
    return CALIBRATION_FILES.get(path, ("mask", _rows_key(rows)),
                                 lambda: read_mask(path, rows=rows))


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
    frame = read_bayer_frame(path, pattern=pattern, rows=rows)
    files = {"bias": bias, "dark": dark, "flat": flat}
    fallback = None
    if pattern is None and any(value is not None for value in files.values()):
        fallback = _file_pattern(path)
    loaded = {name: None if value is None
              else _calibration_frame(os.fspath(value), pattern, fallback, rows)
              for name, value in files.items()}
    bad = None if mask is None else _mask_file(os.fspath(mask), rows)
    if any(v is not None for v in loaded.values()) or bad is not None:
        frame = reduce_frame(frame, mask=bad, **loaded)
    if linearity_limit is not None:
        limit = positive_float(linearity_limit, "linearity_limit")
        frame.meta["LINLIMIT"] = limit
    return frame
