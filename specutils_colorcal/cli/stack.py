"""The ``colorcal stack`` subcommand: registered co-adds of short exposures or a SER video."""

from __future__ import annotations

from ._common import EXIT_OK, UsageError, check_paths, print_json, progress_bar
from ._frames import add_frame_options, frame_keywords

__all__ = ["add_parsers"]


def _cmd_stack(args) -> int:
    import os

    from ..frames.calibration import frame_reducer
    from ..frames.io import write_bayer_frame
    from ..frames.ser import is_ser
    from ..frames.stack import stack_frames

    check_paths(args, inputs=[("FRAME", f) for f in args.frames]
                + [(f"--{k}", getattr(args, k)) for k in ("bias", "dark", "flat", "mask")],
                outputs=[("--output", args.output), ("--table", args.table)])
    videos = [f for f in args.frames if is_ser(f)]
    if videos and len(args.frames) > 1:
        raise UsageError("give one SER video, or FITS frames, not both or several videos "
                         f"({len(videos)} videos among {len(args.frames)} inputs)")
    from ..frames.inputs import check_distinct_exposures

    check_distinct_exposures(args.frames)
    if args.max_shift < 0:
        raise UsageError(f"--max-shift {args.max_shift}: give a number of pixels >= 0")
    for flag, value in (("--flux-tolerance", args.flux_tolerance),
                        ("--flux-clip", args.flux_clip), ("--position-clip", args.position_clip)):
        if not value > 0:
            raise UsageError(f"{flag} {value:g}: give a positive number")
    keywords = dict(frame_keywords(args) or {})
    pattern = args.pattern
    if pattern is not None:
        keywords["BAYERPAT"] = pattern
    reduce = frame_reducer(pattern=pattern, like=os.path.abspath(args.frames[0]),
                           bias=args.bias, dark=args.dark, flat=args.flat, mask=args.mask,
                           linearity_limit=args.linearity_limit)
    trace = None
    if args.trace is not None:
        try:
            trace = float(args.trace)
        except ValueError:
            raise UsageError(f"--trace {args.trace!r}: give the row of the trace's centre") \
                from None
    source = videos[0] if videos else [os.path.abspath(f) for f in args.frames]
    bars = []

    def progress(done, n):
        if not bars:
            bars.append(progress_bar(n, "stacking", quiet=args.json))
        bars[0].update_to(done)

    try:
        result = stack_frames(source, select=args.video_frames, reduce=reduce,
                              keywords=keywords or None, trace=trace,
                              register=not args.no_register, max_shift=args.max_shift,
                              flux_tolerance=args.flux_tolerance, flux_clip=args.flux_clip,
                              position_clip=args.position_clip, progress=progress)
    finally:
        for bar in bars:
            bar.close()
    write_bayer_frame(result.ccd, args.output, overwrite=args.overwrite)
    if args.table is not None:
        from .._utils.files import atomic_output

        with atomic_output(args.table, overwrite=args.overwrite) as tmp:
            result.table.write(tmp, format="ascii.ecsv")
    rejected = result.rejected
    if args.json:
        print_json({"output": args.output, "n_frames": len(result.table),
                    "n_combined": result.n_combined,
                    "rejected": [{"frame": f, "reason": r} for f, r in rejected],
                    "table": args.table})
        return EXIT_OK
    print(f"stacked {result.n_combined} of {len(result.table)} frames -> {args.output}")
    for frame, reason in rejected:
        print(f"  rejected {frame}: {reason}")
    if args.table is not None:
        print(f"  wrote {args.table}")
    return EXIT_OK


def add_parsers(sub) -> None:
    """Register ``stack`` on the ``colorcal`` subparsers ``sub``."""
    p = sub.add_parser("stack", help="register and add short exposures (FITS frames or a "
                       "SER video) into one frame")
    p.add_argument("frames", nargs="+", metavar="FRAME",
                   help="FITS frames, or one SER video (.ser)")
    p.add_argument("--output", required=True, metavar="STACK.fits")
    p.add_argument("--table", default=None, metavar="FRAMES.ecsv",
                   help="also write one row per frame: offset, shift, flux, used, reason")
    p.add_argument("--pattern", default=None, help="CFA pattern replacing BAYERPAT (or a "
                   "video's ColorID)")
    p.add_argument("--trace", default=None, metavar="ROW",
                   help="the trace's row in the frames (default: found)")
    p.add_argument("--no-register", action="store_true",
                   help="add the frames as they are (darks, flats, a lamp that does not move)")
    p.add_argument("--max-shift", type=int, default=16, metavar="PIXELS",
                   help="frames whose trace lies farther from the median are rejected "
                   "(default 16)")
    p.add_argument("--flux-tolerance", type=float, default=0.25, metavar="FRACTION",
                   help="flux difference from the median always kept (default 0.25)")
    p.add_argument("--flux-clip", type=float, default=5.0, metavar="SIGMA",
                   help="flux rejection threshold in robust sigma (default 5)")
    p.add_argument("--position-clip", type=float, default=5.0, metavar="SIGMA",
                   help="trace-position rejection threshold in robust sigma (default 5)")
    add_frame_options(p)
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_stack)
