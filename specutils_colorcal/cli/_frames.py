"""How ``colorcal calibrate`` and ``colorcal batch`` read frames: calibration frames, the
pattern replacing ``BAYERPAT``."""

from __future__ import annotations

__all__ = ["add_frame_options", "frame_settings"]


def add_frame_options(parser) -> None:
    """``--bias``, ``--dark``, ``--flat``, ``--mask``, ``--linearity-limit``."""
    parser.add_argument("--bias", default=None, metavar="BIAS.fits",
                        help="master bias, subtracted from every frame")
    parser.add_argument("--dark", default=None, metavar="DARK.fits",
                        help="master dark (bias removed), scaled by EXPTIME and subtracted")
    parser.add_argument("--flat", default=None, metavar="FLAT.fits",
                        help="master flat, normalised per colour")
    parser.add_argument("--mask", default=None, metavar="MASK.fits",
                        help="bad-pixel mask (FITS image, non-zero = bad; see "
                        "'colorcal badpix')")
    parser.add_argument("--linearity-limit", default=None, type=float, metavar="ADU",
                        help="counts above which the detector is not linear (LINLIMIT): "
                        "pixels above it are excluded like saturated ones")


def frame_settings(args) -> dict:
    """The `~specutils_colorcal.frames.calibration.read_reduced_frame` keywords of the
    options (file paths made absolute, for batch workers in other directories), with the
    ``--pattern`` that replaces the frames' ``BAYERPAT`` (``auto`` reads with the file's
    and lets the calibrator find it)."""
    import os

    pattern = getattr(args, "pattern", None)
    out = {"pattern": None if pattern is None or pattern.strip().lower() == "auto"
           else pattern}
    for key in ("bias", "dark", "flat", "mask"):
        value = getattr(args, key, None)
        out[key] = None if value is None else os.path.abspath(value)
    out["linearity_limit"] = getattr(args, "linearity_limit", None)
    return out
