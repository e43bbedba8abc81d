"""Which exposure an input file holds: the same one twice refused, a changed one found.

A fit of several frames, a batch, a dark series must not count one exposure twice (its
noise would be averaged with itself: an error bar √2 too small). `check_distinct_exposures`
refuses two inputs that are the same file (one path twice, a symbolic or hard link) or
hold the same pixels (a copy, whatever its name or header), naming both.
`input_fingerprint` records what a solution was fitted to (the file's size,
modification time and SHA-256), and `input_changed` says whether a file no longer
matches such a record (``batch --resume`` calibrates it again).
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable, Mapping
from pathlib import Path

from ..exceptions import FrameError

__all__ = ["check_distinct_exposures", "exposure_digest", "input_fingerprint",
           "input_changed", "FINGERPRINT_KEYS"]

#: The ``meta`` keys of a solution that `input_fingerprint` fills.
FINGERPRINT_KEYS = ("input_size", "input_mtime", "input_sha256")

_CHUNK = 2**22


def _hash_range(path, start: int = 0, length: int | None = None) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        handle.seek(start)
        left = length
        while left is None or left > 0:
            chunk = handle.read(_CHUNK if left is None else min(_CHUNK, left))
            if not chunk:
                break
            digest.update(chunk)
            if left is not None:
                left -= len(chunk)
    return digest.hexdigest()


def exposure_digest(path: str | os.PathLike) -> str:
    """SHA-256 of the pixels of the exposure in ``path``: the data of a FITS file's
    first HDU with pixels as stored (so a copy with another header has the same digest),
    else of the whole file (DSLR raw, SER video, a file whose headers do not parse).

    Examples
    --------
    >>> import numpy as np
    >>> from astropy.io import fits
    >>> from specutils_colorcal.frames.inputs import exposure_digest
    >>> tmp = getfixture("tmp_path")
    >>> fits.PrimaryHDU(np.ones((4, 4)), fits.Header({"DATE-OBS": "2026-01-01"})).writeto(
    ...     tmp / "a.fits")
    >>> fits.PrimaryHDU(np.ones((4, 4)), fits.Header({"OBJECT": "copy"})).writeto(
    ...     tmp / "b.fits")
    >>> exposure_digest(tmp / "a.fits") == exposure_digest(tmp / "b.fits")
    True
    """
    path = Path(path)
    span = _fits_data_span(path)
    return _hash_range(path) if span is None else _hash_range(path, *span)


def _fits_data_span(path: Path) -> tuple[int, int] | None:
    """(offset, length) of the data of the first FITS HDU that has any, read from the
    header cards (no astropy: its warnings about a damaged file are the reader's to
    give), or None when the file is not plain FITS."""
    offset, size = 0, os.path.getsize(path)
    with open(path, "rb") as handle:
        for _ in range(64):  # HDUs looked at
            cards: dict[str, str] = {}
            while True:
                handle.seek(offset)
                block = handle.read(2880)
                offset += 2880
                if len(block) < 2880 or (not cards and offset == 2880
                                         and not block.startswith(b"SIMPLE  =")):
                    return None
                for i in range(0, 2880, 80):
                    card = block[i:i + 80].decode("ascii", "replace")
                    key = card[:8].strip()
                    if key == "END":
                        break
                    if card[8:10] == "= ":
                        cards[key] = card[10:].split("/")[0].strip()
                else:
                    continue
                break
            try:
                bitpix, naxis = abs(int(cards["BITPIX"])), int(cards.get("NAXIS", "0"))
                count = 1 if naxis else 0
                for axis in range(1, naxis + 1):
                    count *= int(cards[f"NAXIS{axis}"])
                count = (count + int(cards.get("PCOUNT", "0"))) * int(cards.get("GCOUNT",
                                                                                "1"))
            except (KeyError, ValueError):
                return None
            length = count * bitpix // 8
            if length > 0 and "ZIMAGE" not in cards:
                return offset, length
            offset += -(-length // 2880) * 2880
            if offset >= size:
                return None
    return None


def _identity(path: str):
    try:
        stat = os.stat(path)
        return ("inode", stat.st_dev, stat.st_ino)
    except OSError:
        return ("path", os.path.normcase(os.path.realpath(path)))


def check_distinct_exposures(paths: Iterable[str | os.PathLike], *,
                             what: str = "frame") -> None:
    """Refuse two inputs that are one exposure: the same file (one path twice, a
    symbolic or hard link) or the same pixels (`exposure_digest`: a copy).

    Parameters
    ----------
    paths : iterable of str or os.PathLike
        The inputs of one fit, batch or series.
    what : str
        What they are, for the message ("frame", "dark").

    Raises
    ------
    FrameError
        Naming both inputs and how they are the same.

    Examples
    --------
    >>> import numpy as np
    >>> from astropy.io import fits
    >>> from specutils_colorcal.frames.inputs import check_distinct_exposures
    >>> tmp = getfixture("tmp_path")
    >>> fits.PrimaryHDU(np.ones((4, 4))).writeto(tmp / "a.fits")
    >>> (tmp / "link.fits").symlink_to(tmp / "a.fits")
    >>> check_distinct_exposures([tmp / "a.fits", tmp / "link.fits"])
    Traceback (most recent call last):
    ...
    specutils_colorcal.exceptions.FrameError: frame .../link.fits is the same file as ...
    """
    paths = [os.fspath(p) for p in paths]
    if len(paths) < 2:
        return
    by_file: dict[tuple, str] = {}
    for path in paths:
        key = _identity(path)
        if key in by_file and os.path.abspath(path) == os.path.abspath(by_file[key]):
            raise FrameError(f"{what} {path} is given twice: one exposure counted twice "
                             f"would make the error bar too small; give each {what} once")
        if key in by_file:
            raise FrameError(f"{what} {path} is the same file as {what} {by_file[key]}: one "
                             f"exposure given twice would count its noise twice (an error "
                             f"bar too small); give each {what} once")
        by_file[key] = path
    by_pixels: dict[str, str] = {}
    for path in paths:
        try:
            digest = exposure_digest(path)
        except OSError:
            continue  # a missing or unreadable file is its reader's error
        if digest in by_pixels:
            raise FrameError(f"{what} {path} holds the same pixels as {what} "
                             f"{by_pixels[digest]} (a copy of one exposure): counted twice, "
                             f"its noise would make the error bar too small; give each "
                             f"{what} once")
        by_pixels[digest] = path


def input_fingerprint(path: str | os.PathLike) -> dict:
    """What a solution records of its input: ``input_size`` (bytes), ``input_mtime``
    (ISO 8601, UTC) and ``input_sha256`` (of the whole file).

    Examples
    --------
    >>> from specutils_colorcal.frames.inputs import input_fingerprint
    >>> path = getfixture("tmp_path") / "frame.fits"
    >>> _ = path.write_bytes(b"x" * 2880)
    >>> record = input_fingerprint(path)
    >>> record["input_size"], record["input_sha256"][:12]
    (2880, '55dbd3530e41')
    """
    from datetime import datetime, timezone

    path = Path(path)
    stat = path.stat()
    mtime = datetime.fromtimestamp(stat.st_mtime, tz=timezone.utc)
    return {"input_size": int(stat.st_size),
            "input_mtime": mtime.isoformat(timespec="microseconds"),
            "input_sha256": _hash_range(path)}


def input_changed(path: str | os.PathLike, meta: Mapping) -> str | None:
    """Why ``path`` no longer holds the input a solution's ``meta`` records (its size or
    SHA-256 differ), or None when it still does. A solution without the record (older
    versions) is taken as current; a missing file has changed.

    Examples
    --------
    >>> from specutils_colorcal.frames.inputs import input_changed, input_fingerprint
    >>> path = getfixture("tmp_path") / "frame.fits"
    >>> _ = path.write_bytes(b"x" * 2880)
    >>> meta = input_fingerprint(path)
    >>> input_changed(path, meta) is None
    True
    >>> _ = path.write_bytes(b"y" * 2880)
    >>> input_changed(path, meta)
    'its content changed (SHA-256 ...)'
    """
    if "input_sha256" not in meta:
        return None
    try:
        stat = os.stat(path)
    except OSError:
        return "it is missing"
    if "input_size" in meta and int(meta["input_size"]) != stat.st_size:
        return f"its size changed ({meta['input_size']} -> {stat.st_size} bytes)"
    now, then = _hash_range(path), str(meta["input_sha256"])
    if now != then:
        return (f"its content changed (SHA-256 {then[:12]}... -> {now[:12]}...; "
                f"modified {meta.get('input_mtime', '?')} when it was calibrated)")
    return None
