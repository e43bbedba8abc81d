"""The ``colorcal badpix`` subcommand: a bad-pixel mask from dark frames."""

from __future__ import annotations

from ._common import EXIT_OK, UsageError, check_paths, print_json

__all__ = ["add_parsers"]


#: Frames of a SER video of darks read when --frames does not choose them (each is one
#: dark in memory).
VIDEO_DARKS = 32


def _video_darks(path: str, pattern: str | None, select) -> list:
    """The frames of a SER video of darks (``select``, else `VIDEO_DARKS` spread over it)."""
    import numpy as np

    from ..frames.ser import frame_selection, read_ser

    keywords = None if pattern is None else {"BAYERPAT": pattern}
    with read_ser(path, keywords=keywords) as video:
        if select is None:
            chosen = sorted({int(i) for i in np.linspace(0, len(video) - 1,
                                                         min(len(video), VIDEO_DARKS))})
        else:
            chosen = frame_selection(select, len(video), path)
        return [video.frame(i) for i in chosen]


def _read_dark(path: str, pattern: str | None):
    from ..exceptions import FrameError
    from ..frames.io import read_bayer_frame

    try:
        return read_bayer_frame(path, pattern=pattern)
    except FrameError as exc:
        if pattern is not None or "BAYERPAT" not in str(exc):
            raise
        return read_bayer_frame(path, pattern="RGGB")  # a dark's colours do not matter


def _cmd_badpix(args) -> int:
    import numpy as np
    from astropy.io import fits

    from .._utils.files import atomic_output
    from ..frames.reduce import bad_pixel_mask

    check_paths(args, inputs=[("DARK", d) for d in args.darks],
                outputs=[("--output", args.output)])
    from ..frames.inputs import check_distinct_exposures

    check_distinct_exposures(args.darks, what="dark")
    if args.threshold <= 0:
        raise UsageError(f"--threshold {args.threshold:g}: give a positive number of sigma")
    from ..frames.ser import is_ser

    darks = []
    for path in args.darks:
        if is_ser(path):
            darks += _video_darks(path, args.pattern, args.video_frames)
        else:
            darks.append(_read_dark(path, args.pattern))
    mask = bad_pixel_mask(darks, threshold=args.threshold)
    header = fits.Header()
    header["BUNIT"] = ("", "1: bad pixel, 0: good")
    header["NBAD"] = (int(mask.sum()), "pixels flagged")
    header["BPTHRESH"] = (float(args.threshold), "[sigma] hot/noisy threshold")
    header["NDARKS"] = (len(darks), "dark frames used")
    header["ROWORDER"] = ("TOP-DOWN", "row order of the mask")
    header["HISTORY"] = "colorcal badpix: hot and noisy pixels of " + ", ".join(
        str(p) for p in args.darks)[:60]
    with atomic_output(args.output, overwrite=args.overwrite) as tmp:
        fits.PrimaryHDU(mask.astype(np.uint8), header).writeto(tmp, checksum=True)
    fraction = float(mask.mean())
    if args.json:
        print_json({"output": args.output, "n_bad": int(mask.sum()), "fraction": fraction,
                    "n_darks": len(darks)})
    else:
        print(f"{int(mask.sum())} bad pixels ({fraction:.4%}) in {len(darks)} darks "
              f"-> {args.output}")
    return EXIT_OK


def add_parsers(sub) -> None:
    """Register ``badpix`` on the ``colorcal`` subparsers ``sub``."""
    p = sub.add_parser("badpix", help="bad-pixel mask (hot and noisy pixels) from darks")
    p.add_argument("darks", nargs="+", metavar="DARK",
                   help="dark frames of one exposure time (three or more also find "
                   "noisy pixels)")
    p.add_argument("--output", required=True, metavar="MASK.fits",
                   help="the mask (FITS image, 1 = bad), for --mask")
    p.add_argument("--threshold", type=float, default=5.0, metavar="SIGMA",
                   help="robust sigma above which a pixel is bad (default 5)")
    p.add_argument("--pattern", default=None,
                   help="CFA pattern of the darks when they have no BAYERPAT")
    p.add_argument("--frames", dest="video_frames", default=None, metavar="START:STOP",
                   help="frames of a SER video of darks to use, each one dark (default "
                   f"{VIDEO_DARKS} spread over it)")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_badpix)
