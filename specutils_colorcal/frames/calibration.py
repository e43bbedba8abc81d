"""A raw frame read from disk with its calibration frames applied (CLI and batch).

`read_reduced_frame` reads the frame (`~specutils_colorcal.frames.io.read_bayer_frame`; a
SER video's frames, each reduced, registered and added,
`~specutils_colorcal.frames.stack.stack_frames`) and the bias, dark, flat and bad-pixel
mask files named, the same rows of each when only the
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
from .reading import FitsImage, checked_path, row_range
from .reduce import reduce_frame
from .ser import is_ser, read_ser
from .stack import stack_frames

__all__ = ["CALIBRATION_KEYS", "read_reduced_frame", "read_mask", "crop_rows",
           "frame_reducer"]

#: The calibration settings `read_reduced_frame` takes (CLI options of the same names).
CALIBRATION_KEYS = ("bias", "dark", "flat", "mask", "linearity_limit", "keywords", "select")

_MASK_IMAGE = {"what": "bad-pixel mask",
               "hint": "write it with 'colorcal badpix' or as a FITS image (non-zero = bad)"}


def _rows_key(rows):
    return None if rows is None else (rows.start, rows.stop)


def _video_mean(path: str, pattern):
    """The mean of a SER video's frames (a video of biases, darks or flats)."""
    keywords = None if pattern is None else {"BAYERPAT": pattern}
    result = stack_frames(path, register=False, keywords=keywords)
    ccd, n = result.ccd, result.n_combined
    ccd.data /= n
    ccd.meta["COMBTYPE"] = ("average", "the mean of the video's frames")
    ccd.meta.remove("SATURATE", ignore_missing=True)
    if "EXPTIME" in ccd.meta:
        ccd.meta["EXPTIME"] = ccd.meta["EXPTIME"] / n
    return ccd


def _calibration_frame(path: str, pattern, fallback, rows, unit=None):
    """A bias, dark or flat file, cached; one without ``BUNIT`` is in the frame's
    ``unit`` (no warning for each: the frame's own says it once)."""
    def read():
        if is_ser(path):
            ccd = _video_mean(path, pattern)
            return ccd if rows is None else crop_rows(ccd, rows)
        try:
            return read_bayer_frame(path, pattern=pattern, rows=rows, default_unit=unit)
        except FrameError as exc:
            # a bias or dark written without BAYERPAT: it shares the frame's layout
            if pattern is not None or fallback is None or "BAYERPAT" not in str(exc):
                raise
            return read_bayer_frame(path, pattern=fallback, rows=rows, default_unit=unit)

    return CALIBRATION_FILES.get(path, ("frame", pattern, fallback, _rows_key(rows),
                                        None if unit is None else str(unit)), read)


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


def crop_rows(ccd, rows: slice):
    """The top-down rows ``rows`` of a frame in memory, ``meta["CROPY0"]`` their first."""
    from ..bayer.steps import crop_bayer  # ccdproc: only when a frame is cropped

    window = row_range(rows, ccd.shape[0], str(ccd.meta.get("FILENAME", "the frame")))
    if window is None:
        return ccd
    cropped = crop_bayer(ccd, window[0], window[1], 0, ccd.shape[1])
    cropped.meta["CROPY0"] = window[0]
    return cropped


def read_reduced_frame(path: str | os.PathLike, *, pattern: str | None = None,
                       rows: slice | None = None, bias=None, dark=None, flat=None,
                       mask=None, linearity_limit: float | None = None,
                       keywords: dict | None = None, select=None):
    """Read a raw frame, or a SER video's frames stacked, and apply the calibration files
    named.

    Parameters
    ----------
    path : str or os.PathLike
        The raw frame (FITS or DSLR raw), or a SER video: its frames are reduced one by
        one and added after registering the trace
        (`~specutils_colorcal.frames.stack.stack_frames`).
    pattern : str, optional
        CFA pattern replacing ``BAYERPAT`` (of every frame read).
    rows : slice, optional
        Rows to read (of the frame and of every calibration frame; of a video, the rows
        of the stack).
    bias, dark, flat, mask : str or os.PathLike, optional
        Master bias, master dark (bias removed; scaled by ``EXPTIME``), master flat and
        bad-pixel mask files. A bias, dark or flat without ``BAYERPAT`` takes the
        frame's pattern, one without ``BUNIT`` the frame's unit (without a warning of
        its own). A bias, dark or flat that is a SER video is the mean of its frames.
    linearity_limit : float, optional
        Counts above which the detector is not linear, written as ``LINLIMIT`` (after
        the bias: pixels at or above it are excluded like saturated ones).
    keywords : dict, optional
        Header keywords replacing the frame's (``GAIN``, ``RDNOISE``, ``EXPTIME``: a SER
        video has none), before the calibration files are applied.
    select : slice or str, optional
        The frames of a SER video to use (``"10:200"``); default all.

    Returns
    -------
    `~astropy.nddata.CCDData`
    """
    files = {"bias": bias, "dark": dark, "flat": flat}
    if is_ser(checked_path(path)):
        return _read_video(path, pattern, rows, files, mask, linearity_limit, keywords,
                           select)
    if select is not None:
        raise ValueError(f"{path}: select= (--frames) chooses frames of a SER video; this "
                         "is one frame")
    frame = read_bayer_frame(path, pattern=pattern, rows=rows, keywords=keywords)
    fallback = None
    if pattern is None and any(value is not None for value in files.values()):
        fallback = _file_pattern(path)
    return _reduced(frame, files, mask, linearity_limit, pattern, fallback, rows)


def _reduced(frame, files, mask, linearity_limit, pattern, fallback, rows):
    loaded = {name: None if value is None
              else _calibration_frame(os.fspath(value), pattern, fallback, rows, frame.unit)
              for name, value in files.items()}
    bad = None if mask is None else _mask_file(os.fspath(mask), rows)
    if any(v is not None for v in loaded.values()) or bad is not None:
        frame = reduce_frame(frame, mask=bad, **loaded)
    if linearity_limit is not None:
        limit = positive_float(linearity_limit, "linearity_limit")
        frame.meta["LINLIMIT"] = limit
    return frame


def frame_reducer(*, pattern: str | None = None, like=None, bias=None, dark=None,
                  flat=None, mask=None, linearity_limit: float | None = None):
    """``reduce(ccd) -> ccd`` applying the calibration files named to a whole frame (for
    `~specutils_colorcal.frames.stack.stack_frames`), or None when none is named.

    ``pattern`` is the one the frames were read with; a bias or dark without
    ``BAYERPAT`` takes that of ``like`` (a frame's path: its file's ``BAYERPAT``, a SER
    video's ColorID). The other parameters are those of `read_reduced_frame`.
    """
    files = {"bias": bias, "dark": dark, "flat": flat}
    if all(v is None for v in files.values()) and mask is None and linearity_limit is None:
        return None
    fallback = None
    if pattern is None and like is not None and any(v is not None for v in files.values()):
        fallback = (read_ser(like).pattern if is_ser(like) else _file_pattern(like))

    def reduce(ccd):
        return _reduced(ccd, files, mask, linearity_limit, pattern, fallback, None)

    return reduce


def _read_video(path, pattern, rows, files, mask, linearity_limit, keywords, select):
    """A SER video's frames, each reduced, registered and added; then the rows asked."""
    keywords = dict(keywords or {})
    if pattern is not None:
        keywords["BAYERPAT"] = pattern
    reduce = frame_reducer(pattern=pattern, like=path, mask=mask,
                           linearity_limit=linearity_limit, **files)
    stacked = stack_frames(path, select=select, reduce=reduce, keywords=keywords).ccd
    return stacked if rows is None else crop_rows(stacked, rows)
