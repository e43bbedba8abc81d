"""Colour-filter-array (Bayer) pattern algebra and ccdproc-style Bayer steps.

A pattern is one of ``RGGB``, ``BGGR``, ``GRBG``, ``GBRG`` and names the colours of
``data[0:2, 0:2]`` in top-down row order: ``pattern[0]`` is ``data[0, 0]``,
``pattern[1]`` is ``data[0, 1]``, ``pattern[2]`` is ``data[1, 0]``, ``pattern[3]`` is
``data[1, 1]``. The two greens are told apart as ``G1`` (the green sharing a row with
red) and ``G2`` (the green sharing a row with blue).
"""

from __future__ import annotations

import numpy as np

from .exceptions import PatternError

__all__ = ["PATTERNS", "validate_pattern", "cfa_labels"]

PATTERNS = ("RGGB", "BGGR", "GRBG", "GBRG")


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


def _cell_labels(pattern: str) -> np.ndarray:
    """2x2 array of 'R', 'G1', 'G2', 'B' for ``pattern``."""
    p = validate_pattern(pattern)
    cell = np.array([[p[0], p[1]], [p[2], p[3]]], dtype="<U2")
    red_row = 0 if "R" in cell[0] else 1
    for r in range(2):
        for c in range(2):
            if cell[r, c] == "G":
                cell[r, c] = "G1" if r == red_row else "G2"
    return cell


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
    cell = _cell_labels(pattern)
    return np.tile(cell, ((ny + 1) // 2, (nx + 1) // 2))[:ny, :nx]
