"""Colour-filter-array (Bayer) pattern algebra: patterns, header keywords, crops and flips.

A pattern is one of ``RGGB``, ``BGGR``, ``GRBG``, ``GBRG`` and names the colours of
``data[0:2, 0:2]`` in top-down row order: ``pattern[0]`` is ``data[0, 0]``,
``pattern[1]`` is ``data[0, 1]``, ``pattern[2]`` is ``data[1, 0]``, ``pattern[3]`` is
``data[1, 1]``. The two greens are told apart as ``G1`` (the green sharing a row with
red) and ``G2`` (the green sharing a row with blue).

Header keywords (what colour astro cameras write)
-------------------------------------------------
``BAYERPAT`` names the mosaic of the image read top-down (first row at the top, as the
camera reads it out), ``XBAYROFF``/``YBAYROFF`` shift it (the pixel at top-down
``(y, x)`` has the colour of ``BAYERPAT`` cell ``((y + YBAYROFF) % 2, (x + XBAYROFF) %
2)``), and ``ROWORDER = 'BOTTOM-UP'`` says the rows are stored bottom first, so that
the stored array is the top-down image flipped along axis 0. `resolve_pattern` turns
these into the pattern of ``data[0, 0]``.

Every frame this module (and `specutils_colorcal.frames.io`) returns is normalised: its
``BAYERPAT`` names ``data[0:2, 0:2]`` exactly as held in memory, ``XBAYROFF`` and
``YBAYROFF`` are 0 and ``ROWORDER`` is ``'TOP-DOWN'``, so a consumer may use
``cfa_labels(meta["BAYERPAT"], data.shape)`` directly.

This module is the one place where that algebra lives; the steps on frames are in
`specutils_colorcal.bayer.steps`.
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping

import numpy as np
from astropy.io import fits
from astropy.nddata import CCDData

from .._utils.header import delete_keyword, keyword, meta_copy, set_keyword
from ..exceptions import FrameError, PatternError

__all__ = [
    "PATTERNS",
    "COLORS",
    "validate_pattern",
    "cfa_labels",
    "pattern_after_crop",
    "pattern_after_flip",
    "pattern_after_transpose",
    "pattern_for_row_order",
    "resolve_pattern",
    "frame_pattern",
    "color_mask",
    "color_positions",
    "plane_origin",
    "cell_labels",
    "check_ccd",
    "check_color",
    "check_axis",
    "check_integer",
    "check_row_order",
    "normalised_meta",
    "PATTERN_KEYS",
]

PATTERNS = ("RGGB", "BGGR", "GRBG", "GBRG")

#: Colour-plane labels: red, the green in red's rows, the green in blue's rows, blue.
COLORS = ("R", "G1", "G2", "B")

_ROW_ORDERS = ("TOP-DOWN", "BOTTOM-UP")
_MONO_WORDS = ("MONO", "MONOCHROME", "NONE", "GRAY", "GREY", "L", "BW", "")

PATTERN_KEYS = ("BAYERPAT", "XBAYROFF", "YBAYROFF", "ROWORDER")


# --------------------------------------------------------------------------------------
# pattern algebra
# --------------------------------------------------------------------------------------
def validate_pattern(pattern) -> str:
    """Return the pattern as an upper-case string, or raise `PatternError`.

    Examples
    --------
    >>> from specutils_colorcal.bayer import validate_pattern
    >>> validate_pattern("rggb")
    'RGGB'
    """
    if not isinstance(pattern, str):
        raise PatternError(f"CFA pattern must be a string such as 'RGGB', got {pattern!r}")
    text = pattern.strip().upper()
    if text in PATTERNS:
        return text
    if len(text) != 4 or set(text) - set("RGB"):
        raise PatternError(
            f"CFA pattern {pattern!r} is not supported: only 2x2 Bayer patterns "
            f"{', '.join(PATTERNS)} are (X-Trans and other mosaics are not)"
        )
    raise PatternError(f"unknown CFA pattern {pattern!r}; use one of {', '.join(PATTERNS)}")


def cell_labels(pattern: str) -> np.ndarray:
    """2x2 array of 'R', 'G1', 'G2', 'B' for ``pattern``."""
    p = validate_pattern(pattern)
    cell = np.array([[p[0], p[1]], [p[2], p[3]]], dtype="<U2")
    red_row = 0 if "R" in cell[0] else 1
    for r in range(2):
        for c in range(2):
            if cell[r, c] == "G":
                cell[r, c] = "G1" if r == red_row else "G2"
    return cell


def _cell_pattern(cell) -> str:
    """Pattern string of a 2x2 array of colour letters (labels 'G1'/'G2' count as 'G')."""
    return "".join(str(label)[0] for label in np.asarray(cell).ravel())


def _shape2d(shape) -> tuple[int, int]:
    """``shape`` as two positive ints, or raise."""
    try:
        dims = tuple(shape)
    except TypeError:
        raise TypeError(f"shape must be a (rows, columns) tuple, got {shape!r}") from None
    if len(dims) != 2:
        raise FrameError(f"a CFA frame is 2-D; got shape {dims} with {len(dims)} axes")
    ny, nx = (check_integer(n, "shape") for n in dims)
    if ny < 1 or nx < 1:
        raise FrameError(f"a CFA frame needs at least one row and column, got shape {dims}")
    return ny, nx


def check_integer(value, name: str) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer, got {type(value).__name__} {value!r}")
    return int(value)


def cfa_labels(pattern: str, shape: tuple[int, int]) -> np.ndarray:
    """Colour label ('R', 'G1', 'G2', 'B') of every pixel of a frame of ``shape``.

    Examples
    --------
    >>> from specutils_colorcal.bayer import cfa_labels
    >>> cfa_labels("RGGB", (2, 3))
    array([['R', 'G1', 'R'],
           ['G2', 'B', 'G2']], dtype='<U2')
    """
    ny, nx = (int(n) for n in shape)
    cell = cell_labels(pattern)
    return np.tile(cell, ((ny + 1) // 2, (nx + 1) // 2))[:ny, :nx]


def pattern_after_crop(pattern: str, y0: int, x0: int) -> str:
    """Pattern of a frame cropped to start at row ``y0``, column ``x0``.

    Only the parities of ``y0`` and ``x0`` matter: an odd offset swaps rows (or
    columns) of the 2x2 cell. G1 and G2 keep their names (rows stay rows).

    Examples
    --------
    >>> from specutils_colorcal.bayer import pattern_after_crop
    >>> pattern_after_crop("RGGB", 0, 1)
    'GRBG'
    >>> pattern_after_crop("RGGB", 3, 2)
    'GBRG'
    """
    cell = cell_labels(pattern)
    dy, dx = check_integer(y0, "y0") % 2, check_integer(x0, "x0") % 2
    return _cell_pattern(np.roll(cell, (-dy, -dx), axis=(0, 1)))


def pattern_after_flip(pattern: str, axis: int, length: int) -> str:
    """Pattern of a frame flipped along ``axis`` (0: rows, 1: columns).

    The new first pixel is the old last one along that axis, so the pattern changes
    when the axis ``length`` is even and not when it is odd.

    Examples
    --------
    >>> from specutils_colorcal.bayer import pattern_after_flip
    >>> pattern_after_flip("RGGB", 0, 100)
    'GBRG'
    >>> pattern_after_flip("RGGB", 0, 101)
    'RGGB'
    >>> pattern_after_flip("RGGB", 1, 4008)
    'GRBG'
    """
    axis = check_axis(axis)
    length = check_integer(length, "length")
    if length < 1:
        raise ValueError(f"length must be >= 1, got {length}")
    offsets = [0, 0]
    offsets[axis] = length - 1
    return pattern_after_crop(pattern, *offsets)


def pattern_after_transpose(pattern: str) -> str:
    """Pattern of the transposed frame (``data.T``).

    Red and blue stay on the diagonal; the greens swap places. Because rows become
    columns, the green that shared a row with red (G1) shares a row with blue after
    the transpose: G1 and G2 trade names.

    Examples
    --------
    >>> from specutils_colorcal.bayer import pattern_after_transpose
    >>> pattern_after_transpose("GRBG")
    'GBRG'
    >>> pattern_after_transpose("RGGB")
    'RGGB'
    """
    return _cell_pattern(cell_labels(pattern).T)


def check_axis(axis) -> int:
    axis = check_integer(axis, "axis")
    if axis not in (0, 1):
        raise ValueError(f"axis must be 0 (rows) or 1 (columns) of a 2-D frame, got {axis}")
    return axis


def check_row_order(value, name: str = "ROWORDER") -> str:
    if not isinstance(value, str):
        raise FrameError(f"keyword {name} = {value!r} must be 'TOP-DOWN' or 'BOTTOM-UP'")
    text = value.strip().upper()
    if text not in _ROW_ORDERS:
        raise FrameError(f"keyword {name} = {value!r} is not 'TOP-DOWN' or 'BOTTOM-UP'; "
                         "fix the header")
    return text


def pattern_for_row_order(pattern: str, row_order: str, ny: int) -> str:
    """Convert between the top-down pattern and that of a stored array's first pixel.

    For ``row_order = 'BOTTOM-UP'`` the stored array is the top-down image flipped
    along axis 0 (``ny`` rows), so its pattern is `pattern_after_flip` of the top-down
    one; for ``'TOP-DOWN'`` nothing changes. The conversion is its own inverse.

    Examples
    --------
    >>> from specutils_colorcal.bayer import pattern_for_row_order
    >>> pattern_for_row_order("RGGB", "BOTTOM-UP", 3000)
    'GBRG'
    >>> pattern_for_row_order("RGGB", "BOTTOM-UP", 2999)
    'RGGB'
    """
    if check_row_order(row_order, "row_order") == "BOTTOM-UP":
        return pattern_after_flip(pattern, 0, ny)
    return validate_pattern(pattern)


def _offset(header, key: str) -> int:
    value = keyword(header, key)
    if value is None:
        return 0
    if isinstance(value, str):
        try:
            value = float(value.strip())
        except ValueError:
            raise FrameError(f"keyword {key} = {value!r} is not an integer; fix the header "
                             "(it is the Bayer offset, 0 or 1)") from None
    if isinstance(value, bool) or not isinstance(value, numbers.Real) \
            or not float(value).is_integer():
        raise FrameError(f"keyword {key} = {value!r} is not an integer; fix the header "
                         "(it is the Bayer offset, 0 or 1)")
    return int(value)


def _header_pattern(header, pattern) -> str:
    if pattern is not None:
        try:
            return validate_pattern(pattern)
        except PatternError as exc:
            raise PatternError(f"pattern={pattern!r}: {exc}") from None
    value = keyword(header, "BAYERPAT")
    if value is None:
        raise FrameError(
            "no BAYERPAT keyword: a monochrome camera's frame cannot be colour-calibrated "
            "(use sequential-filter mode); for a colour camera give the CFA pattern, "
            "e.g. pattern='RGGB' (--pattern RGGB)")
    if isinstance(value, str) and value.strip().upper() in _MONO_WORDS:
        raise FrameError(
            f"BAYERPAT = {value!r} marks a monochrome camera's frame, which cannot be "
            "colour-calibrated; use sequential-filter mode, or pattern= if it is a colour frame")
    try:
        return validate_pattern(value)
    except PatternError as exc:
        raise PatternError(f"keyword BAYERPAT: {exc}; fix the header or pass pattern=") \
            from None


def resolve_pattern(header, *, shape: tuple[int, int], pattern: str | None = None,
                    as_stored: bool = False) -> str:
    """The CFA pattern of ``data[0, 0]`` from ``BAYERPAT``, offsets and ``ROWORDER``.

    Parameters
    ----------
    header : `~astropy.io.fits.Header` or dict-like
        Holds ``BAYERPAT`` and optionally ``XBAYROFF``, ``YBAYROFF``, ``ROWORDER``
        (absent offsets are 0, an absent ``ROWORDER`` is ``'TOP-DOWN'``).
    shape : tuple of int
        ``(rows, columns)`` of the stored array (the row count decides whether a
        bottom-up flip changes the pattern).
    pattern : str, optional
        Replaces ``BAYERPAT`` (like a command-line option); offsets and ``ROWORDER``
        still apply.
    as_stored : bool, optional
        If false (default), the pattern of the top-down array, i.e. after a
        ``BOTTOM-UP`` frame's rows have been flipped (what `~specutils_colorcal.frames.io.
        read_bayer_frame` returns). If true, the pattern of the array as stored.

    Returns
    -------
    str
        One of `PATTERNS`.

    Raises
    ------
    FrameError
        No ``BAYERPAT`` (and no ``pattern``), a monochrome marker, or a malformed
        offset or ``ROWORDER``.
    PatternError
        An unknown or non-2x2 pattern.

    Examples
    --------
    >>> from specutils_colorcal.bayer import resolve_pattern
    >>> hdr = {"BAYERPAT": "RGGB", "XBAYROFF": 1, "ROWORDER": "BOTTOM-UP"}
    >>> resolve_pattern(hdr, shape=(100, 200))
    'GRBG'
    >>> resolve_pattern(hdr, shape=(100, 200), as_stored=True)
    'BGGR'
    """
    ny, _ = _shape2d(shape)
    if header is None:
        header = {}
    if not isinstance(header, (Mapping, fits.Header)):
        raise TypeError(f"header must be a FITS Header or dict-like, got "
                        f"{type(header).__name__}")
    base = _header_pattern(header, pattern)
    top_down = pattern_after_crop(base, _offset(header, "YBAYROFF"),
                                  _offset(header, "XBAYROFF"))
    if not as_stored:
        return top_down
    order = keyword(header, "ROWORDER")
    order = "TOP-DOWN" if order is None else check_row_order(order)
    return pattern_for_row_order(top_down, order, ny)


def check_color(color, *, allow_combined: bool = True) -> str:
    if not isinstance(color, str):
        raise TypeError(f"color must be a string such as 'R', got {color!r}")
    text = color.strip().upper()
    allowed = COLORS + ("G",) if allow_combined else COLORS
    if text not in allowed:
        raise ValueError(f"unknown colour {color!r}; use one of {', '.join(allowed)}")
    return text


def color_mask(pattern: str, shape: tuple[int, int], color: str) -> np.ndarray:
    """Boolean image, true where the pixel is of ``color`` ('R', 'G1', 'G2', 'B', 'G').

    ``'G'`` selects both greens.

    Examples
    --------
    >>> from specutils_colorcal.bayer import color_mask
    >>> color_mask("GRBG", (2, 4), "R").astype(int)
    array([[0, 1, 0, 1],
           [0, 0, 0, 0]])
    """
    color = check_color(color)
    labels = cfa_labels(validate_pattern(pattern), _shape2d(shape))
    if color == "G":
        return (labels == "G1") | (labels == "G2")
    return labels == color


def color_positions(pattern: str, shape: tuple[int, int],
                    color: str) -> tuple[np.ndarray, np.ndarray]:
    """True ``(rows, columns)`` of every pixel of ``color``, in row-major order.

    These are the parent frame's pixel indices (pixel centres at integers): the red
    pixel in column 7 is at x = 7. Same order as ``np.nonzero(color_mask(...))``.

    Examples
    --------
    >>> from specutils_colorcal.bayer import color_positions
    >>> rows, cols = color_positions("RGGB", (4, 4), "B")
    >>> rows.tolist(), cols.tolist()
    ([1, 1, 3, 3], [1, 3, 1, 3])
    """
    return np.nonzero(color_mask(pattern, shape, color))


def plane_origin(pattern: str, color: str) -> tuple[int, int]:
    """``(row, column)`` of the first pixel of a single-colour plane ('R', 'G1', 'G2', 'B').

    The plane is ``data[row::2, column::2]``.

    Examples
    --------
    >>> from specutils_colorcal.bayer import plane_origin
    >>> plane_origin("GBRG", "R")
    (1, 0)
    """
    color = check_color(color, allow_combined=False)
    r, c = np.argwhere(cell_labels(pattern) == color)[0]
    return int(r), int(c)


# --------------------------------------------------------------------------------------
# frames
# --------------------------------------------------------------------------------------
def check_ccd(ccd, name: str = "ccd") -> CCDData:
    """Raise unless ``ccd`` is a 2-D real-valued CCDData."""
    if not isinstance(ccd, CCDData):
        raise TypeError(f"{name} must be an astropy CCDData, got {type(ccd).__name__}")
    kind = np.asarray(ccd.data).dtype.kind
    if kind == "b":
        raise FrameError(f"{name} holds boolean data, not pixel values; "
                         "pass the frame's counts (a mask belongs in ccd.mask)")
    if kind == "c":
        raise FrameError(f"{name} holds complex data; a CFA frame holds real counts")
    if kind not in "uif":
        raise FrameError(f"{name} holds {np.asarray(ccd.data).dtype} data; "
                         "a CFA frame holds numeric counts")
    if ccd.data.ndim != 2:
        raise FrameError(f"{name} has shape {ccd.data.shape}: a CFA frame is one 2-D mosaic "
                         "(a cube or demosaiced RGB image cannot be used)")
    return ccd


def frame_pattern(ccd: CCDData) -> str:
    """The CFA pattern of ``ccd.data[0, 0]`` as held in memory, from ``ccd.meta``.

    ``BAYERPAT``, offsets and ``ROWORDER`` are resolved with `resolve_pattern`
    (``as_stored=True``: a ``BOTTOM-UP`` meta means the array holds the rows bottom
    first, as `~astropy.nddata.CCDData.read` returns them).

    Examples
    --------
    >>> import numpy as np
    >>> from astropy.nddata import CCDData
    >>> from specutils_colorcal.bayer import frame_pattern
    >>> ccd = CCDData(np.zeros((4, 6)), unit="adu",
    ...               meta={"BAYERPAT": "RGGB", "ROWORDER": "BOTTOM-UP"})
    >>> frame_pattern(ccd)
    'GBRG'
    """
    check_ccd(ccd)
    return resolve_pattern(ccd.meta, shape=ccd.shape, as_stored=True)


def normalised_meta(meta, pattern: str):
    """Copy of ``meta`` whose pattern keywords name ``data[0, 0]`` as held."""
    out = meta_copy(meta)
    for key in PATTERN_KEYS:
        delete_keyword(out, key)
    set_keyword(out, "BAYERPAT", pattern, "CFA pattern of data[0:2, 0:2], top-down")
    set_keyword(out, "XBAYROFF", 0, "Bayer x offset (applied)")
    set_keyword(out, "YBAYROFF", 0, "Bayer y offset (applied)")
    set_keyword(out, "ROWORDER", "TOP-DOWN", "BAYERPAT applies to the rows as held")
    return out
