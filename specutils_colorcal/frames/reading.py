"""The one reading core of every frame reader (private).

Bayer frames (`~specutils_colorcal.frames.io.read_bayer_frame`, FITS and DSLR raw),
monochrome frames (`~specutils_colorcal.frames.monochrome.read_filter_frame`),
calibration frames and bad-pixel masks (`~specutils_colorcal.frames.calibration`) and
the partial reads built on them (`~specutils_colorcal.frames.partial`) check their path
with `checked_path` and open a FITS image with `FitsImage`, so that a bad file has one
answer whichever reader meets it (the message always starts with the file's path):

=============================  =====================  ===================================
the file                       exception              message
=============================  =====================  ===================================
missing                        `FileNotFoundError`    "no such file; check the path"
a directory, FIFO or device    `UnsafePathError`      "the <what> is a directory, not a
                                                      regular file; give a file"
not readable (permissions)     `PermissionError`      "cannot be read (Permission denied);
                                                      check the file's permissions"
not FITS, or corrupt           `FrameError`           "not a readable FITS file (...)"
shorter than its headers say   `FrameError`           "the FITS file is truncated (...)"
no image HDU with pixels       `FrameError`           "no 2-D image HDU (HDUs: ...)"
not 2-D                        `FrameError`           "the image has shape ... (3-D)"
not numbers                    `FrameError`           "complex128 data cannot be a <what>"
CHECKSUM or DATASUM wrong      `FrameError`           "HDU <i> does not match its DATASUM
                                                      (...): the file was changed or
                                                      damaged after it was written"
=============================  =====================  ===================================

A ``CHECKSUM`` or ``DATASUM`` keyword, when the file has one, is verified for the HDU
read and the primary HDU (`verify_checksums`; astropy's ``verify_checksum`` and
``verify_datasum``, on the bytes of the file: no pixels are converted).

`FitsImage` reads every header of the file (a truncated file is refused at once, before
any pixel is read) but no data; `FitsImage.read` then reads the rows asked for, a block
of rows at a time, as float64 (or as a boolean mask), so a large file never sits in
memory in its own type beside its float copy.
"""

from __future__ import annotations

import numbers
import os
from pathlib import Path

import numpy as np
from astropy import units as u
from astropy.io import fits

from .._utils.files import check_input
from .._utils.warn import warn
from ..exceptions import FrameError

__all__ = ["checked_path", "open_fits", "has_image", "FitsImage", "check_image_array", "row_range",
           "fits_unit", "mask_nonfinite", "ascii_name", "verify_checksums"]

#: Pixels read at once by `FitsImage.read` (a block of whole rows, at least two).
_BLOCK_PIXELS = 2**21


def checked_path(path, *, what: str = "frame") -> Path:
    """``path`` as a Path, after checking that it names a regular file this process can
    read (see the module's table for the errors)."""
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}")
    path = check_input(path, what=what)
    try:
        with open(path, "rb"):
            pass
    except PermissionError as exc:
        raise PermissionError(f"{path}: cannot be read ({exc.strerror}); check the file's "
                              "permissions") from None
    except OSError as exc:
        raise OSError(f"{path}: cannot be read ({exc.strerror})") from None
    return path


def _unreadable(path, what: str, detail) -> FrameError:
    return FrameError(f"{path}: {what} ({detail}); the file is incomplete or corrupt, "
                      "copy or write it again")


def open_fits(path: Path) -> fits.HDUList:
    """HDUList of ``path`` with every header read (a truncated file is refused) and no
    data loaded yet: only the HDUs used are (a file with hundreds of extensions costs
    their headers, not their data).

    astropy's own warnings while it opens the file (a truncated file, extra bytes after
    the last HDU) are left to the caller's filters: recording them would take
    `warnings.catch_warnings`, which is not thread-safe. The truncation is found from the
    HDUs' extents instead (the numbers astropy's warning compares, padding included), also
    when the filters turn that warning into an error. An uncompressed file is opened
    here, so that it is closed also when astropy stops half way (it would leave its own
    file open); a compressed one (no ``SIMPLE`` card at its start) is left to astropy.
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
        raise _unreadable(path, "the FITS file is truncated" if "truncated" in str(exc)
                          else "not a readable FITS file", exc) from None
    size = os.path.getsize(path)
    # (each HDU's own fileinfo: the HDUList's checks the cards, which warns for bad ones)
    expected = max((info["datLoc"] + info["datSpan"]
                    for info in (hdu.fileinfo() for hdu in hdul) if info), default=0)
    if plain and expected > size:
        hdul.close()
        raise _unreadable(path, "the FITS file is truncated",
                          f"it holds {size} bytes, its headers announce {expected}")
    return hdul


def verify_checksums(hdul: fits.HDUList, index: int, path) -> None:
    """A FrameError naming the file and HDU unless HDU ``index`` matches its ``DATASUM``
    and ``CHECKSUM`` keywords (when it has them; tile-compressed HDUs are left to
    astropy)."""
    hdu = hdul[index]
    if isinstance(hdu, fits.CompImageHDU):
        return
    header = hdu.header
    for key, check in (("DATASUM", hdu.verify_datasum), ("CHECKSUM", hdu.verify_checksum)):
        if key not in header:
            continue
        try:
            result = check()
        except (OSError, ValueError, TypeError) as exc:
            raise _unreadable(path, f"HDU {index}'s {key} cannot be verified", exc) from None
        if result == 0:
            what = "pixels" if key == "DATASUM" else "header or pixels"
            raise FrameError(f"{path}: HDU {index} does not match its {key} "
                             f"({header[key]!r}): its {what} were changed or damaged after "
                             "it was written; copy the file again from its source (if you "
                             "changed it on purpose, write it with new checksums: "
                             "writeto(..., checksum=True), or delete CHECKSUM and DATASUM)")


def has_image(hdu) -> bool:
    """Whether ``hdu`` is an image HDU with pixels (from its header: no data read)."""
    return (isinstance(hdu, (fits.PrimaryHDU, fits.ImageHDU, fits.CompImageHDU))
            and len(hdu.shape) >= 1 and min(hdu.shape) > 0)


def check_image_array(shape, dtype, source: str, *, what: str = "frame",
                      cfa: bool = False) -> None:
    """A FrameError unless an image of ``shape`` and ``dtype`` can be a 2-D ``what`` of
    numbers (``cfa``: a CFA mosaic, at least one 2x2 cell and not a demosaiced RGB
    image)."""
    shape, ndim = tuple(shape), len(shape)
    if cfa and ndim == 3 and 3 in (shape[0], shape[-1]):
        raise FrameError(f"{source}: shape {shape} is an already-demosaiced RGB image "
                         f"({ndim}-D); save the raw CFA mosaic instead (turn debayering off)")
    if ndim > 2:
        raise FrameError(f"{source}: the image has shape {shape} ({ndim}-D); a {what} is "
                         "one 2-D image - extract a single frame of the cube")
    if ndim != 2:
        raise FrameError(f"{source}: the image has shape {shape} ({ndim}-D); a {what} is "
                         "a 2-D image")
    kind = np.dtype(dtype).kind
    if kind == "b" or kind == "c" or kind not in "uif":
        raise FrameError(f"{source}: {np.dtype(dtype)} data cannot be a {what} of counts; "
                         "write the image as integers or floats")
    if cfa and min(shape) < 2:
        raise FrameError(f"{source}: shape {shape} is smaller than one 2x2 CFA cell")


def row_range(rows, ny: int, source: str) -> tuple[int, int] | None:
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


class FitsImage:
    """The image HDU of a FITS file that a frame reader reads, checked and still open.

    Parameters
    ----------
    path : str or os.PathLike
        The file (checked with `checked_path`).
    hdu : int or str, optional
        HDU index or EXTNAME; default the first image HDU with pixels.
    what : str
        What the image is to be, for the messages ("CFA frame", "bad-pixel mask").
    hint : str
        What to do when the file has no image HDU.
    cfa : bool
        Check the image as a CFA mosaic (`check_image_array`).

    Attributes
    ----------
    path, hdul, hdu, index, shape, header, source
        The file, its HDUs, the image HDU, its index, shape and header (as in the file),
        and ``"<path> HDU <index>"`` for messages.

    Use it as a context manager (the file is closed at the end).
    """

    def __init__(self, path, *, hdu: int | str | None = None, what: str = "frame",
                 hint: str = "give a FITS image", cfa: bool = False):
        self.path = checked_path(path, what=what)
        self.hdul = open_fits(self.path)
        try:
            self.hdu, self.index = self._pick(hdu, hint)
            self.shape = tuple(self.hdu.shape)
            self.source = f"{self.path} HDU {self.index}"
            for checked in sorted({0, self.index}):
                verify_checksums(self.hdul, checked, self.path)
            first = self._section((slice(0, 1),) * len(self.shape))
            check_image_array(self.shape, first.dtype, self.source, what=what, cfa=cfa)
        except BaseException:
            self.hdul.close()
            raise
        self.header = self.hdu.header

    def _pick(self, hdu, hint: str):
        hdul, path = self.hdul, self.path
        if hdu is not None:
            if isinstance(hdu, bool) or not isinstance(hdu, (numbers.Integral, str)):
                raise TypeError(f"hdu must be an HDU index or EXTNAME, got {hdu!r}")
            try:
                index = hdul.index_of(hdu)
            except (KeyError, IndexError):
                raise FrameError(f"{path}: has no HDU {hdu!r} ({len(hdul)} HDUs)") from None
            if not has_image(hdul[index]):
                raise FrameError(f"{path}: HDU {hdu!r} is not an image with data")
            return hdul[index], index
        for index, item in enumerate(hdul):
            if has_image(item):
                return item, index
        raise FrameError(f"{path}: no 2-D image HDU (HDUs: "
                         f"{', '.join(type(h).__name__ for h in hdul)}); {hint}")

    def _section(self, index) -> np.ndarray:
        try:
            return np.asarray(self.hdu.section[index])
        except (OSError, ValueError) as exc:
            raise _unreadable(self.path, "not a readable FITS file", exc) from None

    def stored_rows(self, window: tuple[int, int] | None, flip: bool) -> slice:
        """The rows on disk of the top-down rows ``window`` (first, stop); all for None."""
        ny = self.shape[0]
        y0, y1 = (0, ny) if window is None else window
        return slice(ny - y1, ny - y0) if flip else slice(y0, y1)

    def read(self, window: tuple[int, int] | None = None, *, flip: bool = False,
             as_mask: bool = False) -> np.ndarray:
        """The top-down rows ``window`` (first, stop; default all) as float64, or as a
        boolean array (non-zero: True) with ``as_mask``; ``flip`` when the rows are
        stored bottom-up. A FrameError if the file's data cannot be read."""
        stored = self.stored_rows(window, flip)
        n, width = stored.stop - stored.start, self.shape[1]
        data = np.empty((n, width), dtype=bool if as_mask else np.float64)
        step = max(2, _BLOCK_PIXELS // max(width, 1))
        for a in range(0, n, step):
            b = min(a + step, n)
            rows = self._section(slice(stored.start + a, stored.start + b))
            if as_mask:
                rows = rows != 0
            if flip:
                data[n - b:n - a] = rows[::-1]
            else:
                data[a:b] = rows
        return data

    def close(self) -> None:
        self.hdul.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def fits_unit(unit, header, source: str, *, warn_missing: bool = True,
              fix: str = "fix the header or pass unit="):
    """The data's unit: ``unit`` if given, else the header's ``BUNIT``, else adu (with a
    warning if ``warn_missing``). A FrameError for a ``BUNIT`` astropy does not know."""
    if unit is not None:
        if not isinstance(unit, (str, u.UnitBase)):
            raise TypeError(f"unit must be a str or astropy unit, got {type(unit).__name__}")
        try:
            return u.Unit(unit)
        except ValueError:
            raise ValueError(f"unit={unit!r} is not a unit astropy knows") from None
    bunit = header.get("BUNIT") if header is not None else None
    if bunit is None or (isinstance(bunit, str) and not bunit.strip()):
        if warn_missing:
            warn(f"{source}: no BUNIT keyword; assuming the data are in adu "
                 "(pass unit= to say otherwise)")
        return u.adu
    try:
        return u.Unit(str(bunit).strip(), parse_strict="raise")
    except ValueError:
        raise FrameError(f"{source}: keyword BUNIT = {bunit!r} is not a unit astropy knows; "
                         f"{fix}") from None


def mask_nonfinite(data: np.ndarray, mask, source: str):
    """``mask`` with the NaN and infinite pixels of ``data`` added (with a warning that
    counts them); a FrameError when every pixel is."""
    bad = ~np.isfinite(data)
    count = int(bad.sum())
    if count == data.size:
        raise FrameError(f"{source}: every pixel is NaN or infinite")
    if count:
        warn(f"{source}: {count} NaN or infinite pixel{'s' if count > 1 else ''} "
             "masked")
        mask = bad if mask is None else (mask | bad)
    return mask


def ascii_name(name: str) -> str:
    """``name`` in printable ASCII, as a FITS header value must be: other characters as
    Python escapes (``lämp.fits`` -> ``l\\xe4mp.fits``).

    Examples
    --------
    >>> from specutils_colorcal.frames.reading import ascii_name
    >>> print(ascii_name("lämp é.fits"))
    l\xe4mp \xe9.fits
    """
    text = str(name).encode("ascii", "backslashreplace").decode("ascii")
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
