"""Reading a monochrome FITS frame (sequential-filter mode) as `~astropy.nddata.CCDData`.

The file is opened and checked by the reading core every frame reader shares
(`~specutils_colorcal.frames.reading`), so a missing, unreadable, truncated or
non-FITS file, or one without a 2-D image of numbers, gets the answer it gets from
`~specutils_colorcal.frames.io.read_bayer_frame`.
"""

from __future__ import annotations

import os

import numpy as np
from astropy.nddata import CCDData

from ..bayer.pattern import check_row_order
from ..exceptions import FrameError
from .reading import FitsImage, fits_unit

__all__ = ["read_filter_frame"]


def read_filter_frame(path: str | os.PathLike, *, hdu: int | str | None = None) -> CCDData:
    """Read a monochrome FITS frame as a float `~astropy.nddata.CCDData`.

    The image is the primary HDU, or the first image HDU with data (or ``hdu``, an index
    or EXTNAME); its header becomes the meta (``FILTER``, ``EXPTIME``, ``GAIN``,
    ``RDNOISE``, ``SATURATE``; less ``BUNIT``, ``BZERO`` and ``BSCALE``); the unit is
    ``BUNIT`` (default adu). The rows are returned top-down, as the Bayer reader returns
    them (a ``ROWORDER = 'BOTTOM-UP'`` file's rows flipped, the meta's ``ROWORDER`` then
    ``'TOP-DOWN'``); non-finite pixels are masked.

    Raises
    ------
    FileNotFoundError
        No such file.
    UnsafePathError
        A directory, FIFO or device, not a regular file.
    PermissionError
        A file this process may not read.
    FrameError
        Not FITS, truncated or corrupt, no image HDU, an image that is not 2-D or not of
        numbers, a ``BUNIT`` astropy does not know, a ``ROWORDER`` other than
        ``TOP-DOWN`` or ``BOTTOM-UP`` (each message names the file).

    Examples
    --------
    >>> import numpy as np
    >>> from astropy.io import fits
    >>> from specutils_colorcal.frames import read_filter_frame
    >>> path = getfixture("tmp_path") / "g.fits"
    >>> header = fits.Header({"FILTER": "G", "EXPTIME": 30.0})
    >>> fits.PrimaryHDU(np.arange(6, dtype=np.uint16).reshape(2, 3), header).writeto(path)
    >>> frame = read_filter_frame(path)
    >>> frame.data[1], frame.unit, frame.meta["FILTER"]
    (array([3., 4., 5.]), Unit("adu"), 'G')
    """
    with FitsImage(path, hdu=hdu, what="frame", hint="give a monochrome FITS frame") as image:
        header = image.header.copy()
        order = header.get("ROWORDER")
        try:
            flip = order is not None and check_row_order(order) == "BOTTOM-UP"
        except FrameError as exc:
            raise FrameError(f"{image.source}: {exc}") from None
        data = image.read(flip=flip)
        unit = fits_unit(None, header, image.source, warn_missing=False,
                         fix="fix the header")
    for key in ("BUNIT", "BZERO", "BSCALE"):
        header.remove(key, ignore_missing=True)
    if order is not None:
        header["ROWORDER"] = ("TOP-DOWN", "rows returned top-down")
    mask = ~np.isfinite(data)
    return CCDData(data, unit=unit, meta=header, mask=mask if mask.any() else None)
