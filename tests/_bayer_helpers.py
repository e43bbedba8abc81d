"""Shared helpers for the Bayer tests: brute-force label images, camera-like files."""

from __future__ import annotations

import numpy as np
from astropy.io import fits

PATTERNS = ("RGGB", "BGGR", "GRBG", "GBRG")


def reference_labels(pattern: str, shape, yoff: int = 0, xoff: int = 0) -> np.ndarray:
    """Label of every pixel, pixel by pixel, straight from the definition.

    Pixel ``(y, x)`` has the colour of ``pattern`` cell ``((y + yoff) % 2, (x + xoff) % 2)``;
    a green is 'G1' when its cell row holds the red, else 'G2'.
    """
    ny, nx = shape
    out = np.empty((ny, nx), dtype="<U2")
    for y in range(ny):
        for x in range(nx):
            cy, cx = (y + yoff) % 2, (x + xoff) % 2
            letter = pattern[2 * cy + cx]
            if letter == "G":
                letter = "G1" if "R" in pattern[2 * cy:2 * cy + 2] else "G2"
            out[y, x] = letter
    return out


def pattern_of(labels: np.ndarray) -> str:
    """Pattern string read off the first 2x2 cell of a label image."""
    return "".join(str(label)[0] for label in labels[:2, :2].ravel())


def swap_greens(labels: np.ndarray) -> np.ndarray:
    """G1 <-> G2 (what a transpose does to the names)."""
    out = labels.copy()
    out[labels == "G1"] = "G2"
    out[labels == "G2"] = "G1"
    return out


def header_twin(pattern: str, yoff: int, xoff: int) -> str:
    """The BAYERPAT that, with these offsets, gives ``pattern`` at top-down [0, 0].

    Found by brute force over the four patterns with `reference_labels`.
    """
    target = reference_labels(pattern, (2, 2))
    for candidate in PATTERNS:
        if np.array_equal(reference_labels(candidate, (2, 2), yoff, xoff), target):
            return candidate
    raise AssertionError("no twin pattern")


def write_camera_fits(path, data, **keywords) -> None:
    """Write ``data`` as a camera would: integer pixels (uint16 via BZERO) and keywords."""
    header = fits.Header()
    for key, value in keywords.items():
        header[key.upper()] = value
    hdu = fits.PrimaryHDU(np.asarray(data), header=header)
    hdu.writeto(path, overwrite=True)


def make_dng(path, pattern: str, shape, margin, *, black=(60, 61, 62, 63), white=4000,
             seed=1) -> np.ndarray:
    """A small uncompressed CFA DNG; returns the full raw array written.

    ``pattern`` names the CFA at the ActiveArea origin ``margin = (top, left)``;
    ``black`` is a 2x2 BlackLevel (same origin). LibRaw needs images of >= 22 pixels.
    """
    import tifffile

    top, left = margin
    ny, nx = shape
    full = np.full((ny + top + 1, nx + left + 2), 7, np.uint16)
    rng = np.random.default_rng(seed)
    full[top:top + ny, left:left + nx] = rng.integers(100, 3000, size=shape)
    codes = {"R": 0, "G": 1, "B": 2}
    tags = [
        (271, "s", 0, "Test", True),
        (272, "s", 0, "Bayer", True),
        (33421, "H", 2, (2, 2), True),                       # CFARepeatPatternDim
        (33422, "B", 4, bytes(codes[c] for c in pattern), True),  # CFAPattern
        (50706, "B", 4, (1, 4, 0, 0), True),                 # DNGVersion
        (50708, "s", 0, "Test Bayer", True),                 # UniqueCameraModel
        (50713, "H", 2, (2, 2), True),                       # BlackLevelRepeatDim
        (50714, "H", 4, tuple(black), True),                 # BlackLevel
        (50717, "H", 1, (white,), True),                     # WhiteLevel
        (50721, "2i", 9, (1, 1, 0, 1, 0, 1, 0, 1, 1, 1, 0, 1, 0, 1, 0, 1, 1, 1), True),
        (50778, "H", 1, (21,), True),                        # CalibrationIlluminant1
        (50829, "I", 4, (top, left, top + ny, left + nx), True),  # ActiveArea
    ]
    tifffile.imwrite(path, full, photometric=32803, compression=None, subfiletype=0,
                     extratags=tags, metadata=None)
    return full
