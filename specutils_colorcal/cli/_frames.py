"""How ``colorcal calibrate`` and ``colorcal batch`` read frames: calibration frames, the
pattern replacing ``BAYERPAT``."""

from __future__ import annotations

__all__ = ["add_frame_options", "add_video_options", "frame_settings", "frame_keywords"]


def add_video_options(parser) -> None:
    """``--frames``, ``--gain``, ``--read-noise``, ``--exptime``: for SER videos (whose
    headers have no gain, read noise or exposure time) and frames lacking them."""
    parser.add_argument("--frames", dest="video_frames", default=None,
                        metavar="START:STOP",
                        help="frames of a SER video to use, e.g. 10:200 (default all); a "
                        "video is its frames registered and added (see 'colorcal stack')")
    parser.add_argument("--gain", type=float, default=None, metavar="E/ADU",
                        help="electrons per ADU (GAIN), replacing the header's")
    parser.add_argument("--read-noise", type=float, default=None, metavar="E",
                        help="read noise in electrons of one frame (RDNOISE), replacing "
                        "the header's")
    parser.add_argument("--exptime", type=float, default=None, metavar="S",
                        help="exposure time of one frame in seconds (EXPTIME), replacing "
                        "the header's")


def frame_keywords(args) -> dict | None:
    """The header keywords of ``--gain``, ``--read-noise``, ``--exptime`` (None if none)."""
    from ._common import UsageError

    out = {}
    for option, key, allow_zero in (("gain", "GAIN", False), ("read_noise", "RDNOISE", True),
                                    ("exptime", "EXPTIME", True)):
        value = getattr(args, option, None)
        if value is None:
            continue
        if not (value > 0 or (allow_zero and value == 0)) or value != value:
            flag = "--" + option.replace("_", "-")
            raise UsageError(f"{flag} {value:g}: give a positive number"
                             + (" (or 0)" if allow_zero else ""))
        out[key] = float(value)
    return out or None


def add_frame_options(parser) -> None:
    """``--bias``, ``--dark``, ``--flat``, ``--mask``, ``--linearity-limit`` and the video
    options (`add_video_options`)."""
    from ._parse import positive_number

    add_video_options(parser)
    parser.add_argument("--bias", default=None, metavar="BIAS.fits",
                        help="master bias, subtracted from every frame")
    parser.add_argument("--dark", default=None, metavar="DARK.fits",
                        help="master dark (bias removed), scaled by EXPTIME and subtracted")
    parser.add_argument("--flat", default=None, metavar="FLAT.fits",
                        help="master flat, normalised per colour")
    parser.add_argument("--mask", default=None, metavar="MASK.fits",
                        help="bad-pixel mask (FITS image, non-zero = bad; see "
                        "'colorcal badpix')")
    parser.add_argument("--linearity-limit", default=None, type=positive_number,
                        metavar="ADU",
                        help="counts above which the detector is not linear (LINLIMIT): "
                        "pixels above it are excluded like saturated ones (default: "
                        "those whose level is 0.95 of SATURATE or more)")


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
    out["keywords"] = frame_keywords(args)
    out["select"] = getattr(args, "video_frames", None)
    return out
