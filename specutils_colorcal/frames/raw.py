"""DSLR raw files (CR2, NEF, ARW, DNG, ...) as float64 CFA frames, through rawpy.

rawpy is the optional ``raw`` extra. `read_raw_frame` reads ``raw_image_visible`` with its
colour filter array (``raw_pattern``/``color_desc``; 2x2 Bayer mosaics only), subtracts
the black level of each channel and records it, the white level and the visible area's
position in the meta; `~specutils_colorcal.frames.io.read_bayer_frame` calls it for
files whose suffix is one of `RAW_SUFFIXES` or whose first bytes are a TIFF header. The
path and the image are checked as for every reader (`~specutils_colorcal.frames.reading`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from astropy import units as u
from astropy.io import fits
from astropy.nddata import CCDData

from .._utils.warn import warn
from ..bayer.pattern import cfa_labels, normalised_meta, validate_pattern
from ..exceptions import FrameError, PatternError
from .reading import ascii_name, check_image_array, fits_unit, mask_nonfinite

__all__ = ["RAW_SUFFIXES", "is_raw", "read_raw_frame"]

#: File name suffixes read through rawpy (anything else is read as FITS).
RAW_SUFFIXES = (".dng", ".cr2", ".cr3", ".crw", ".nef", ".nrw", ".arw", ".srf", ".sr2",
                ".raf", ".orf", ".rw2", ".pef", ".srw", ".3fr", ".erf", ".kdc", ".dcr",
                ".mrw", ".mef", ".mos", ".iiq", ".x3f", ".raw", ".rwl")


def is_raw(path: Path) -> bool:
    """Whether ``path`` (an existing, readable file) is read as a DSLR raw file."""
    if path.suffix.lower() in RAW_SUFFIXES:
        return True
    with open(path, "rb") as stream:
        head = stream.read(6)
    # FITS starts with 'SIMPLE'; TIFF-based raw formats with 'II*' or 'MM*'
    return head[:4] in (b"II*\x00", b"MM\x00*")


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
    check_image_array(visible.shape, visible.dtype, source, what="CFA frame", cfa=True)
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
    the_unit = u.adu if unit is None else fits_unit(unit, None, source)
    mask = mask_nonfinite(data, None, source)
    return CCDData(data, unit=the_unit, mask=mask, meta=meta)


def read_raw_frame(path: Path, pattern, unit) -> CCDData:
    """The frame of the DSLR raw file ``path`` (already checked), as `_frame_from_raw`."""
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
