"""Reading a monochrome FITS frame (sequential-filter mode) as `~astropy.nddata.CCDData`."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from astropy import units as u
from astropy.io import fits
from astropy.nddata import CCDData

from ..exceptions import FrameError

__all__ = ["read_filter_frame"]


def read_filter_frame(path: str | os.PathLike, *, hdu: int | None = None):
    """Read a monochrome FITS frame as a float `~astropy.nddata.CCDData`.

    The image is the primary HDU, or the first image HDU with data; its header becomes
    the meta (``FILTER``, ``EXPTIME``, ``GAIN``, ``RDNOISE``, ``SATURATE``); the unit is
    ``BUNIT`` (default ADU). Non-finite pixels are masked.

    Raises
    ------
    FrameError
        Missing file, no 2-D image, or an unreadable file (the message names it).
    """
    path = Path(path)
    if not path.is_file():
        raise FrameError(f"{path}: no such frame file")
    try:
        with fits.open(path, memmap=False) as hdul:
            if hdu is None:
                found = [h for h in hdul if getattr(h, "data", None) is not None
                         and getattr(h, "is_image", False)]
                if not found:
                    raise FrameError(f"{path}: no image HDU with data")
                image = found[0]
            else:
                image = hdul[hdu]
            data = np.array(image.data, dtype=float)
            header = image.header.copy()
    except OSError as exc:
        raise FrameError(f"{path}: not a readable FITS file ({exc})") from None
    if data.ndim != 2:
        raise FrameError(f"{path}: the image has {data.ndim} dimensions; a 2-D frame is needed")
    bunit = str(header.get("BUNIT", "adu")).strip() or "adu"
    try:
        unit = u.Unit(bunit)
    except ValueError:
        raise FrameError(f"{path}: BUNIT {bunit!r} is not a unit") from None
    for key in ("BUNIT", "BZERO", "BSCALE"):
        header.remove(key, ignore_missing=True)
    mask = ~np.isfinite(data)
    return CCDData(data, unit=unit, meta=header, mask=mask if mask.any() else None)
